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
