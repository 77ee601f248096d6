#![allow(clippy::unwrap_used)]
//! The repo's genesis.json is what rl and chain compute today (a change in rl's init or the
//! arm's observation breaks this loudly), and malformed genesis files fail with a message
//! naming the field.

mod support;

use std::path::Path;

use swarm_worker::genesis::{NodeGenesis, build_config, compute_values};

fn repo_genesis() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../genesis.json");
    std::fs::read_to_string(path).expect("the repo's genesis.json")
}

#[test]
fn repo_genesis_loads_and_matches_rl() {
    let g = NodeGenesis::from_json(&repo_genesis()).unwrap_or_else(|e| {
        panic!("genesis.json no longer matches rl/chain ({e}); regenerate it with `cargo run --release -p swarm-node --bin swarm-genesis -- genesis.json --timestamp-ms T` (T: the timestamp it has)")
    });
    let values = compute_values(g.genesis.config()).unwrap();
    assert_eq!(values.param_count, g.genesis.config().model.param_count);
    assert_eq!(g.genesis.state().model_root().to_hex(), values.model_root);
    assert_eq!(g.genesis.config().chain_name, "swarm-rl-devnet");
}

/// DESIGN.md §3.8's worked example is the repo's genesis.json: a re-implementer can check
/// their canonical JSON against these figures.
#[test]
fn the_specs_worked_example_is_the_repo_genesis() {
    let g = NodeGenesis::from_json(&repo_genesis()).unwrap();
    let value = serde_json::to_value(g.genesis.config()).unwrap();
    let mut c = String::new();
    swarm_chain::genesis::canonical_json(&value, &mut c);
    assert_eq!(c.len(), EXAMPLE_C_BYTES);
    assert!(c.starts_with(r#"{"aggregation":{"rule":"sqrt_scaled_median"},"arm":{"action_cost":0.1,"action_mode":"discrete","#));
    assert!(c.contains(r#""swarm_clip":{"exponent":0.5,"max":0.3}"#));
    assert!(
        c.ends_with(r#""server_optimizer":{"kind":"sgd","lr":1.0},"timestamp_ms":1797090193513}"#)
    );
    let msgs_root: String = g
        .genesis
        .config()
        .config_hash()
        .unwrap()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(msgs_root, EXAMPLE_MSGS_ROOT);
    assert_eq!(g.genesis.chain_id().to_hex(), EXAMPLE_CHAIN_ID);
}

const EXAMPLE_C_BYTES: usize = 1868;
const EXAMPLE_MSGS_ROOT: &str = "bc765604285c95b4b7609ce376f5b149260e03697b71c72cc1af17de924f7f7b";
const EXAMPLE_CHAIN_ID: &str = "02c8a5cb0e6e6acbed30511d450a8331c4599e7b8b698a4cb51990f81e071ccb";

/// Edits the repo's genesis and returns the load error text.
fn error_after(edit: impl FnOnce(&mut serde_json::Value)) -> String {
    let mut v: serde_json::Value = serde_json::from_str(&repo_genesis()).unwrap();
    edit(&mut v);
    match NodeGenesis::from_json(&v.to_string()) {
        Ok(_) => panic!("edited genesis still loads"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn malformed_genesis_names_the_field() {
    type Edit = fn(&mut serde_json::Value);
    let cases: [(&str, Edit); 7] = [
        ("arm.bogus", |v| v["arm"]["bogus"] = 1.into()),
        ("arm.max_steps", |v| v["arm"]["max_steps"] = "many".into()),
        ("ppo.epochs", |v| v["ppo"]["epochs"] = (-1).into()),
        ("ppo.adam_beta1", |v| v["ppo"]["adam_beta1"] = 1.5.into()),
        ("model.param_count", |v| {
            let n = v["model"]["param_count"].as_u64().unwrap();
            v["model"]["param_count"] = (n - 1).into();
        }),
        ("model.obs_dim", |v| {
            v["arm"]["observe_motor_targets"] = false.into();
        }),
        ("model_root", |v| v["model"]["init_seed"] = 2.into()),
    ];
    for (field, edit) in cases {
        let msg = error_after(edit);
        assert!(
            msg.contains(field),
            "error for {field} does not name it: {msg}"
        );
    }
}

#[test]
fn env_overrides_apply_only_within_the_rules() {
    let g = NodeGenesis::from_json(&repo_genesis()).unwrap();
    let arm = g
        .local_arm(&[("link_masses.0".to_owned(), "1.1".to_owned())])
        .unwrap();
    assert_eq!(arm.link_masses[0], 1.1);
    assert_eq!(g.arm.link_masses[0], 1.0, "genesis arm unchanged");
    let msg = g
        .local_arm(&[("max_steps".to_owned(), "10".to_owned())])
        .unwrap_err()
        .to_string();
    assert!(msg.contains("max_steps"), "{msg}");
    let msg = g
        .local_arm(&[("link_masses.0".to_owned(), "100".to_owned())])
        .unwrap_err()
        .to_string();
    assert!(msg.contains("link_masses"), "{msg}");
}

#[test]
fn generated_test_genesis_is_consistent() {
    let spec = support::test_spec(0x207f_ffff);
    let config = build_config(&spec).unwrap();
    let text = serde_json::to_string(&config).unwrap();
    NodeGenesis::from_json(&text).unwrap();
}

/// A pixel genesis: the arm's image, `model.conv` over it, and a layout rl computes with
/// the convolutions first; an arm and a conv stack that disagree are refused by name.
#[test]
fn pixel_genesis_builds_and_mismatches_are_named() {
    let mut spec = support::test_spec(0x207f_ffff);
    spec.arm.pixels = 32;
    spec.conv_layers = Some(swarm_worker::genesis::pixel_conv_layers());
    spec.hidden = vec![16];
    let config = build_config(&spec).unwrap();
    let conv = config
        .model
        .conv
        .clone()
        .expect("a pixel genesis carries model.conv");
    assert_eq!(
        (conv.input.height, conv.input.width, conv.input.channels),
        (32, 32, 3)
    );
    assert_eq!(config.model.obs_dim, 32 * 32 * 3);
    // 32x32x3 -> (8x8 s4) 7x7x16 -> (4x4 s2) 2x2x32 = 128 -> 16 -> 9 and -> 16 -> 1.
    let conv_params = (16 * 192 + 16) + (32 * 256 + 32);
    let actor = conv_params + (16 * 128 + 16) + (9 * 16 + 9);
    let critic = conv_params + (16 * 128 + 16) + (16 + 1);
    assert_eq!(config.model.actor_params as usize, actor);
    assert_eq!(config.model.param_count as usize, actor + critic);
    let text = serde_json::to_string(&config).unwrap();
    NodeGenesis::from_json(&text).unwrap();
    // Feature points: the 2 x 2 x 32 maps become 64 values, so only the first dense layer
    // changes (64 inputs instead of 128), and the flag is in the file.
    let mut points = spec.clone();
    points.spatial_softmax = true;
    let with_points = build_config(&points).unwrap();
    assert!(
        with_points
            .model
            .conv
            .as_ref()
            .is_some_and(|c| c.spatial_softmax)
    );
    assert_eq!(
        with_points.model.param_count as usize,
        actor + critic - 2 * (16 * 64)
    );
    NodeGenesis::from_json(&serde_json::to_string(&with_points).unwrap()).unwrap();

    let load = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        edit(&mut v);
        NodeGenesis::from_json(&v.to_string())
            .map(|_| ())
            .unwrap_err()
            .to_string()
    };
    // A state arm under a conv model, and a conv model whose image is not the arm's.
    let msg = load(&|v| {
        v["arm"]["pixels"] = 0.into();
        v["model"]["obs_dim"] = 20.into();
        v["model"]["conv"]["input"] = serde_json::json!({"height": 20, "width": 1, "channels": 1});
    });
    assert!(msg.contains("model.conv"), "{msg}");
    let msg = load(&|v| {
        v["model"]["conv"]["input"] = serde_json::json!({"height": 64, "width": 16, "channels": 3});
    });
    assert!(msg.contains("model.conv"), "{msg}");
    // A kernel larger than its input is rl's refusal, named too.
    let msg = load(&|v| v["model"]["conv"]["layers"][1]["kernel"] = 9.into());
    assert!(msg.contains("model.conv"), "{msg}");
    // The spec path: pixels without conv layers.
    spec.conv_layers = None;
    assert!(
        build_config(&spec)
            .unwrap_err()
            .to_string()
            .contains("model.conv")
    );
}
