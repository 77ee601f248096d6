//! Genesis loading: every field checked, errors that name the field, and a chain id that
//! commits to the whole config.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::type_complexity)]

use serde_json::Value;
use swarm_chain::state::{ModelState, ServerOptimizer};
use swarm_chain::testkit::{DIM, TINY, initial_params, tiny, tiny_config};
use swarm_chain::{ChainError, Genesis, GenesisConfig};

fn edited(edit: impl FnOnce(&mut Value)) -> String {
    let mut v: Value = serde_json::from_str(TINY).unwrap();
    edit(&mut v);
    v.to_string()
}

fn parse_err(text: &str) -> (String, String) {
    match GenesisConfig::from_json(text) {
        Err(ChainError::GenesisParse { field, problem }) => (field, problem),
        other => panic!("expected GenesisParse, got {other:?}"),
    }
}

fn field_err(text: &str) -> String {
    match GenesisConfig::from_json(text) {
        Err(ChainError::GenesisField { field, .. }) => field.to_string(),
        other => panic!("expected GenesisField, got {other:?}"),
    }
}

#[test]
fn tiny_genesis_loads_and_builds_block_zero() {
    let g = tiny();
    let h = g.header();
    assert_eq!(h.height, 0);
    assert_eq!(h.parent, swarm_chain::BlockHash::ZERO);
    assert_eq!(h.update_count, 0);
    assert_eq!(h.nonce, 0);
    assert_eq!(h.timestamp_ms, g.config().timestamp_ms);
    assert_eq!(h.model_root, g.state().model_root());
    assert_eq!(g.chain_id().as_bytes(), h.hash().as_bytes());
    assert_eq!(g.block().hash(), h.hash());
    // Loading from the file gives the same chain.
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/genesis-tiny.json");
    let g2 = Genesis::new(GenesisConfig::load(&path).unwrap(), initial_params(DIM)).unwrap();
    assert_eq!(g2.chain_id(), g.chain_id());
}

#[test]
fn unknown_field_is_named() {
    let (field, problem) = parse_err(&edited(|v| {
        v["limits"]["max_updatez"] = 3.into();
    }));
    assert!(field.starts_with("limits"), "{field}");
    assert!(problem.contains("max_updatez"), "{problem}");
    let (field, _) = parse_err(&edited(|v| {
        v["model"]["action"] = serde_json::json!({"discrete": [3], "extra": 1});
    }));
    assert!(field.starts_with("model.action"), "{field}");
    let (field, _) = parse_err(&edited(|v| {
        v["surprise"] = true.into();
    }));
    assert_eq!(field, "surprise");
}

#[test]
fn wrong_type_is_named() {
    let (field, problem) = parse_err(&edited(|v| {
        v["limits"]["max_updates"] = "four".into();
    }));
    assert_eq!(field, "limits.max_updates");
    assert!(problem.contains("invalid type"), "{problem}");
    let (field, _) = parse_err(&edited(|v| {
        v["difficulty"]["asert"]["half_life_ms"] = 0.into();
    }));
    assert!(field.starts_with("difficulty.asert"), "{field}");
    let (field, _) = parse_err(&edited(|v| {
        v["model"]["model_root"] = "xyz".into();
    }));
    assert_eq!(field, "model.model_root");
}

#[test]
fn out_of_range_is_named() {
    let cases: [(&str, fn(&mut Value)); 18] = [
        ("limits.min_updates", |v| {
            v["limits"]["min_updates"] = 0.into();
        }),
        ("limits.max_updates", |v| {
            v["limits"]["max_updates"] = 0.into();
        }),
        ("limits.max_msg_bytes", |v| {
            v["limits"]["max_msg_bytes"] = 439.into();
        }),
        ("limits.max_block_bytes", |v| {
            v["limits"]["max_block_bytes"] = 100.into();
        }),
        ("limits.max_update_norm", |v| {
            v["limits"]["max_update_norm"] = (-1.0).into();
        }),
        // Below 1 the block's median update itself would be an outlier.
        ("limits.max_norm_to_median", |v| {
            v["limits"]["max_norm_to_median"] = 0.5.into();
        }),
        ("limits.max_norm_to_median", |v| {
            v["limits"]["max_norm_to_median"] = (-2.0).into();
        }),
        ("limits.max_step_norm", |v| {
            v["limits"]["max_step_norm"] = 0.0.into();
        }),
        ("limits.max_step_norm", |v| {
            v["limits"]["max_step_norm"] = (-1.0).into();
        }),
        ("limits.max_samples", |v| {
            v["limits"]["max_samples"] = 0.into();
        }),
        // 4096 updates at this claim would overflow the u64 block total.
        ("limits.max_samples", |v| {
            v["limits"]["max_samples"] = (u64::MAX / 4000).into();
        }),
        ("model.actor_params", |v| {
            v["model"]["actor_params"] = 64.into();
        }),
        // hidden [4]: layers 0 and 1; a proper, ascending subset of them.
        ("model.shared_layers", |v| {
            v["model"]["shared_layers"] = serde_json::json!([]);
        }),
        ("model.shared_layers", |v| {
            v["model"]["shared_layers"] = serde_json::json!([0, 1]);
        }),
        ("model.shared_layers", |v| {
            v["model"]["shared_layers"] = serde_json::json!([2]);
        }),
        ("model.shared_layers", |v| {
            v["model"]["shared_layers"] = serde_json::json!([1, 1]);
        }),
        ("chain_name", |v| v["chain_name"] = "".into()),
        ("difficulty.initial_target", |v| {
            v["difficulty"]["initial_target"] = "0x2100ffff".into();
        }),
    ];
    for (name, edit) in cases {
        assert_eq!(field_err(&edited(edit)), name);
    }
    // The aggregation rule's own minimum binds min_updates.
    let text = edited(|v| v["aggregation"] = serde_json::json!({"rule": "trimmed_mean", "k": 1}));
    assert_eq!(field_err(&text), "limits.min_updates");
}

#[test]
fn model_root_and_param_count_are_checked() {
    let mut params = initial_params(DIM);
    params[3] += 1.0;
    match Genesis::new(tiny_config(), params) {
        Err(ChainError::GenesisModelRoot { got, expected }) => {
            assert_ne!(got, expected);
            assert_eq!(expected, tiny_config().model.model_root);
        }
        other => panic!("expected GenesisModelRoot, got {other:?}"),
    }
    match Genesis::new(tiny_config(), vec![0.0; 63]) {
        Err(ChainError::GenesisParamCount {
            got: 63,
            expected: 64,
        }) => {}
        other => panic!("expected GenesisParamCount, got {other:?}"),
    }
    // The file's check value is the root of the documented initial parameters.
    let root = ModelState::genesis(initial_params(DIM), &ServerOptimizer::Sgd { lr: 1.0 })
        .unwrap()
        .model_root();
    assert_eq!(root, tiny_config().model.model_root);
}

#[test]
fn chain_id_commits_to_every_field_and_not_to_key_order() {
    let base = tiny().chain_id();
    let edits: [fn(&mut Value); 5] = [
        |v| v["ppo"]["clip"] = 0.3.into(),
        |v| v["arm"]["max_steps"] = 101.into(),
        |v| v["bootstrap_peers"] = serde_json::json!(["/ip4/127.0.0.1/tcp/4001"]),
        |v| v["limits"]["staleness_blocks"] = 2.into(),
        |v| v["chain_name"] = "other".into(),
    ];
    for edit in edits {
        let c = GenesisConfig::from_json(&edited(edit)).unwrap();
        let g = Genesis::new(c, initial_params(DIM)).unwrap();
        assert_ne!(g.chain_id(), base);
    }
    // Same content, different key order and whitespace: same chain.
    let v: Value = serde_json::from_str(TINY).unwrap();
    let mut reordered = serde_json::Map::new();
    let obj = v.as_object().unwrap();
    let mut keys: Vec<_> = obj.keys().collect();
    keys.reverse();
    for k in keys {
        reordered.insert(k.clone(), obj[k].clone());
    }
    let text = serde_json::to_string_pretty(&Value::Object(reordered)).unwrap();
    let g = Genesis::new(
        GenesisConfig::from_json(&text).unwrap(),
        initial_params(DIM),
    )
    .unwrap();
    assert_eq!(g.chain_id(), base);
}

#[test]
fn momentum_genesis_loads_and_its_buffer_starts_at_zero() {
    let opt = ServerOptimizer::Momentum { lr: 0.5, beta: 0.9 };
    let momentum = serde_json::json!({"kind": "momentum", "lr": 0.5, "beta": 0.9});
    // The model_root check value covers the (zero) buffer: the sgd file's root is refused.
    let text = edited(|v| v["server_optimizer"] = momentum.clone());
    assert!(matches!(
        Genesis::new(
            GenesisConfig::from_json(&text).unwrap(),
            initial_params(DIM)
        ),
        Err(ChainError::GenesisModelRoot { .. })
    ));
    let root = ModelState::genesis(initial_params(DIM), &opt)
        .unwrap()
        .model_root();
    let text = edited(|v| {
        v["server_optimizer"] = momentum;
        v["model"]["model_root"] = root.to_hex().into();
    });
    let config = GenesisConfig::from_json(&text).unwrap();
    assert_eq!(config.server_optimizer, opt);
    // Canonical JSON hashes the f32 fields widened to f64, keys sorted.
    let mut canon = String::new();
    swarm_chain::genesis::canonical_json(&serde_json::to_value(&config).unwrap(), &mut canon);
    assert!(
        canon.contains(
            r#""server_optimizer":{"beta":0.8999999761581421,"kind":"momentum","lr":0.5}"#
        ),
        "{canon}"
    );
    let g = Genesis::new(config, initial_params(DIM)).unwrap();
    assert_ne!(g.chain_id(), tiny().chain_id());
    assert_eq!(
        g.state().optimizer(),
        &swarm_chain::state::OptimizerState::Momentum(vec![0.0; DIM])
    );
    assert_eq!(g.header().model_root, root);
    assert_ne!(root, tiny().header().model_root);
    // Out-of-range parameters are refused, each by its name.
    for (opt, name) in [
        (
            serde_json::json!({"kind": "momentum", "lr": 0.5, "beta": 1.0}),
            "server_optimizer.beta",
        ),
        (
            serde_json::json!({"kind": "momentum", "lr": 0.0, "beta": 0.9}),
            "server_optimizer.lr",
        ),
    ] {
        let text = edited(|v| v["server_optimizer"] = opt);
        match GenesisConfig::from_json(&text) {
            Err(ChainError::BadParameter { field, .. }) => assert_eq!(field, name),
            other => panic!("expected BadParameter for {name}, got {other:?}"),
        }
    }
}

/// `model.conv` (obs_dim 4 as a 2 x 2 x 1 image): the image must hold exactly the
/// observation, the stack must be non-empty with every size >= 1, and its layers count
/// for `shared_layers`.
#[test]
fn conv_models_are_checked() {
    let with_conv = |conv: Value| edited(move |v| v["model"]["conv"] = conv);
    let layer = serde_json::json!({"channels": 2, "kernel": 1, "stride": 1});
    let input = serde_json::json!({"height": 2, "width": 2, "channels": 1});
    let cases = [
        (
            "model.conv.input",
            serde_json::json!({"input": {"height": 3, "width": 2, "channels": 1}, "layers": [layer]}),
        ),
        (
            "model.conv.layers",
            serde_json::json!({"input": input, "layers": []}),
        ),
        (
            "model.conv.layers",
            serde_json::json!({"input": input, "layers": [{"channels": 2, "kernel": 0, "stride": 1}]}),
        ),
    ];
    for (name, conv) in cases {
        assert_eq!(field_err(&with_conv(conv)), name);
    }
    let (field, _) = parse_err(&with_conv(serde_json::json!({"input": input})));
    assert!(field.starts_with("model.conv"), "{field}");
    // With one convolution the layers are 0 (conv), 1 (hidden) and 2 (output): [2] is a
    // proper subset, which it is not without the convolution.
    let text = edited(|v| {
        v["model"]["conv"] = serde_json::json!({"input": input, "layers": [layer]});
        v["model"]["shared_layers"] = serde_json::json!([2]);
    });
    GenesisConfig::from_json(&text).expect("one conv layer makes [2] a proper subset");
}
