//! `swarm-cli` (the binary) on a small stored chain: every command through `--data-dir`,
//! the same answers through `--rpc` (an in-process RPC server over a copy of the store),
//! the model file and its layout, the learning curve's rows and files, `verify` on a good
//! chain and on one whose stored block 4 was corrupted, `eval` against rl's own
//! evaluation, and errors that name what was not found.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod support;

use support::procs::{self, Run};

use std::path::{Path, PathBuf};
use std::sync::Arc;

use ed25519_dalek::SigningKey;
use serde_json::Value;
use swarm_chain::blocktree::{Chain, ChainOptions};
use swarm_chain::testkit::seal_with_pow;
use swarm_chain::validate::l2_norm;
use swarm_chain::{Block, BlockHash, UpdateMsg, UpdateParts, UpdateStats, build_template};
use swarm_node::chain_service::now_ms;
use swarm_node::metrics::Metrics;
use swarm_node::rpc::{self, RpcCtx};
use swarm_worker::genesis::{NodeGenesis, build_config};

/// Blocks mined on genesis.
const HEIGHT: u64 = 6;

/// A stored chain: the data dir, the genesis file, and what the test knows about it.
struct Fixture {
    _tmp: tempfile::TempDir,
    root: PathBuf,
    data: PathBuf,
    genesis_file: PathBuf,
    genesis: NodeGenesis,
    hashes: Vec<BlockHash>,
    /// Every update, by height.
    msgs: Vec<Vec<UpdateMsg>>,
}

/// Updates on `base` for block `height`: `1 + height % 3` of them, with stats that
/// differ per update and per height (so the curve has something to show).
fn updates(g: &NodeGenesis, base: BlockHash, height: u64) -> Vec<UpdateMsg> {
    let dim = g.genesis.config().model.param_count as usize;
    (0..1 + height % 3)
        .map(|i| {
            let mut sk = [7u8; 32];
            sk[..8].copy_from_slice(&height.to_le_bytes());
            sk[8..16].copy_from_slice(&i.to_le_bytes());
            let update = (0..dim)
                .map(|j| ((j as u64 * 7 + height * 13 + i * 5) % 41) as f32 / 400.0 - 0.05)
                .collect();
            let parts = UpdateParts {
                chain_id: g.genesis.chain_id(),
                base,
                pseudonym: [0; 32],
                update,
                samples: 64 + 8 * i,
                stats: UpdateStats {
                    episodes: 2 + i as u32,
                    mean_return: height as f32 + 0.5 * i as f32,
                    success_rate: ((height * 10 + i) % 101) as f32 / 100.0,
                },
                shares: Vec::new(),
            };
            UpdateMsg::sign(parts, &SigningKey::from_bytes(&sk))
        })
        .collect()
}

fn fixture() -> Fixture {
    fixture_of(HEIGHT, ChainOptions::default())
}

/// A stored chain of `height` blocks, kept as `opts` says.
fn fixture_of(height: u64, opts: ChainOptions) -> Fixture {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().to_owned();
    let mut spec = support::test_spec(0x207f_ffff);
    spec.timestamp_ms = now_ms() - 3_600_000;
    let genesis_file = support::write_genesis(&root, &spec);
    let genesis = NodeGenesis::from_config(build_config(&spec).unwrap()).unwrap();
    let data = root.join("data");
    let mut chain = Chain::open_with(&data, genesis.genesis.clone(), opts).unwrap();
    let mut hashes = vec![chain.tip().hash];
    let mut msgs = vec![Vec::new()];
    let tip = height;
    for height in 1..=tip {
        let parent = chain.tip().hash;
        let ph = chain.header(&parent).unwrap();
        let ps = chain.tip_state().clone();
        let candidates = updates(&genesis, parent, height);
        let t = build_template(
            &genesis.genesis,
            &chain,
            &ph,
            &ps,
            candidates.clone(),
            ph.timestamp_ms + 300,
        )
        .unwrap();
        assert_eq!(t.msgs.len(), candidates.len(), "height {height}");
        let block = Block::new(seal_with_pow(t.header), t.msgs);
        chain.accept_block(block, now_ms()).unwrap();
        hashes.push(chain.tip().hash);
        msgs.push(candidates);
    }
    assert_eq!(chain.tip().height, tip);
    Fixture {
        _tmp: tmp,
        root,
        data,
        genesis_file,
        genesis,
        hashes,
        msgs,
    }
}

impl Fixture {
    /// `--data-dir DATA --genesis FILE` then `args`.
    fn dir_args(&self, args: &[&str]) -> Vec<String> {
        self.args_in(&self.data, args)
    }

    /// `--data-dir DIR --genesis FILE` then `args`: another store of this chain (a copy).
    fn args_in(&self, dir: &Path, args: &[&str]) -> Vec<String> {
        let mut v = vec![
            "--data-dir".to_owned(),
            dir.display().to_string(),
            "--genesis".to_owned(),
            self.genesis_file.display().to_string(),
        ];
        v.extend(args.iter().map(|s| (*s).to_owned()));
        v
    }

    /// A copy of the data dir (two processes cannot open one store).
    fn copy_data(&self, name: &str) -> PathBuf {
        let to = self.root.join(name);
        std::fs::create_dir_all(&to).unwrap();
        for e in std::fs::read_dir(&self.data).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
        to
    }
}

fn cli_in(dir: Option<&Path>, args: &[String]) -> Run {
    procs::run(procs::SWARM_CLI, args, dir, &[])
}

fn cli(args: &[String]) -> Run {
    procs::cli(args)
}

fn ok(args: &[String]) -> String {
    let r = cli(args);
    assert_eq!(r.code, 0, "swarm-cli {args:?} failed: {}", r.stderr);
    r.stdout
}

fn json(args: &[String]) -> Value {
    let mut a = args.to_vec();
    a.push("--json".to_owned());
    serde_json::from_str(&ok(&a)).unwrap()
}

fn strs(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| (*s).to_owned()).collect()
}

/// An RPC server over a copy of the fixture's store, on its own runtime.
struct Server {
    url: String,
    dir: PathBuf,
    _svc: support::Services,
    _rt: tokio::runtime::Runtime,
}

fn serve(f: &Fixture) -> Server {
    let dir = f.copy_data("served");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let chain = Chain::open(&dir, f.genesis.genesis.clone()).unwrap();
    let _enter = rt.enter();
    let svc = support::services(chain);
    let ctx = RpcCtx {
        chain: svc.chain.clone(),
        mempool: svc.mempool.clone(),
        net: None,
        metrics: Arc::new(Metrics::default()),
        start_height: 0,
    };
    let (addr, _task) = rt
        .block_on(rpc::serve("127.0.0.1:0".parse().unwrap(), ctx))
        .unwrap();
    Server {
        url: format!("http://{addr}"),
        dir,
        _svc: svc,
        _rt: rt,
    }
}

fn rpc_args(url: &str, args: &[&str]) -> Vec<String> {
    let mut v = strs(&["--rpc", url]);
    v.extend(strs(args));
    v
}

#[test]
fn status_head_block_and_blocks_from_the_data_dir() {
    let f = fixture();
    let tip = f.hashes[HEIGHT as usize];

    let s = json(&f.dir_args(&["status"]));
    assert_eq!(s["height"], HEIGHT);
    assert_eq!(s["tip"], tip.to_hex());
    assert_eq!(s["genesis"], f.hashes[0].to_hex());
    assert_eq!(s["chain_id"], f.genesis.genesis.chain_id().to_hex());
    assert!(s["live"].is_null(), "a data dir has no live figures");
    let text = ok(&f.dir_args(&["status"]));
    assert!(
        text.contains(&tip.to_hex()) && text.contains("swarm-rl-test"),
        "{text}"
    );

    let head = json(&f.dir_args(&["head"]));
    assert_eq!(head["hash"], tip.to_hex());
    assert_eq!(head["height"], HEIGHT);
    assert_eq!(head["parent"], f.hashes[HEIGHT as usize - 1].to_hex());

    // Block 4 by height and by hash: header fields, then each update.
    let b = json(&f.dir_args(&["block", "4"]));
    let by_hash = json(&f.dir_args(&["block", &f.hashes[4].to_hex()]));
    assert_eq!(b, by_hash);
    assert_eq!(b["header"]["hash"], f.hashes[4].to_hex());
    assert_eq!(b["header"]["update_count"], 2);
    assert_eq!(b["best_chain"], true);
    let shown = b["msgs"].as_array().unwrap();
    assert_eq!(shown.len(), f.msgs[4].len());
    for m in &f.msgs[4] {
        let v = shown
            .iter()
            .find(|v| v["id"] == m.id().to_hex())
            .expect("every update is listed");
        assert_eq!(v["pseudonym"], hex::encode(m.pseudonym()));
        assert_eq!(v["samples"], m.samples());
        assert_eq!(v["episodes"], m.stats().episodes);
        let norm = v["update_norm"].as_f64().unwrap();
        assert!((norm - l2_norm(m.update())).abs() < 1e-9, "{norm}");
    }
    let text = ok(&f.dir_args(&["block", "4"]));
    for m in &f.msgs[4] {
        assert!(text.contains(&m.id().to_hex()), "{text}");
    }

    // The table: every height, its hash prefix and update count.
    let rows = json(&f.dir_args(&["blocks", "--from", "2", "--to", "5"]));
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for (r, h) in rows.iter().zip(2u64..) {
        assert_eq!(r["height"], h);
        assert_eq!(r["hash"], f.hashes[h as usize].to_hex());
        assert_eq!(r["updates"], f.msgs[h as usize].len());
        let steps: u64 = f.msgs[h as usize].iter().map(UpdateMsg::samples).sum();
        assert_eq!(r["env_steps"], steps);
    }
    let table = ok(&f.dir_args(&["blocks"]));
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(
        lines.len(),
        1 + HEIGHT as usize + 1,
        "header + heights 0..=6:\n{table}"
    );
    assert!(lines[0].contains("height") && lines[0].contains("mean_return"));
    assert!(
        lines[4].trim_start().starts_with('3') && lines[4].contains(&f.hashes[3].to_hex()[..16])
    );
}

#[test]
fn rpc_and_data_dir_give_the_same_output() {
    let f = fixture();
    let server = serve(&f);
    let id = f.msgs[5][1].id().to_hex();
    let hash2 = f.hashes[2].to_hex();
    let commands: [&[&str]; 7] = [
        &["head"],
        &["block", "3"],
        &["block", &hash2],
        &["blocks"],
        &["msg", &id],
        &["curve"],
        &["eval", "6", "--episodes", "2"],
    ];
    for c in commands {
        let by_rpc = ok(&rpc_args(&server.url, c));
        let by_dir = ok(&f.dir_args(c));
        assert_eq!(by_rpc, by_dir, "swarm-cli {c:?}");
        assert_eq!(
            json(&rpc_args(&server.url, c)),
            json(&f.dir_args(c)),
            "swarm-cli {c:?} --json"
        );
    }
    // status: the same chain fields, plus what only a running node knows.
    let mut by_rpc = json(&rpc_args(&server.url, &["status"]));
    let by_dir = json(&f.dir_args(&["status"]));
    assert_eq!(by_rpc["live"]["peers"], 0);
    assert_eq!(by_rpc["live"]["mempool"]["count"], 0);
    by_rpc["live"] = Value::Null;
    assert_eq!(by_rpc, by_dir);

    let m = json(&rpc_args(&server.url, &["msg", &id]));
    assert_eq!(m["block"], f.hashes[5].to_hex());
    assert_eq!(m["mean_return"], 5.5);

    // The same model file either way.
    let (a, b) = (f.root.join("rpc.f32"), f.root.join("dir.f32"));
    ok(&rpc_args(
        &server.url,
        &["model", "5", "--out", a.to_str().unwrap()],
    ));
    ok(&f.dir_args(&["model", "5", "--out", b.to_str().unwrap()]));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

    // The verification replays the blocks the node serves.
    let v = json(&rpc_args(&server.url, &["verify"]));
    assert_eq!(v["ok"], true);
    assert_eq!(v["blocks"], HEIGHT);

    // The served store is locked by its (running) chain service.
    let r = cli(&f.args_in(&server.dir, &["status"]));
    assert_eq!(r.code, 1);
    assert!(
        r.stderr.contains("in use by a running node") && r.stderr.contains("--rpc"),
        "{}",
        r.stderr
    );
    let r = cli(&rpc_args(&server.url, &["block", "99"]));
    assert_eq!(r.code, 1);
    assert_eq!(r.stderr.trim(), "swarm-cli: block at height 99 not found");
}

#[test]
fn model_export_writes_the_params_and_their_layout() {
    let f = fixture();
    let out = f.root.join("model.f32");
    let text = ok(&f.dir_args(&["model", "4", "--out", out.to_str().unwrap()]));
    assert!(text.contains(&f.hashes[4].to_hex()), "{text}");

    let chain = Chain::open(&f.data, f.genesis.genesis.clone()).unwrap();
    let state = chain.state_at(&f.hashes[4]).unwrap().unwrap();
    let model = &f.genesis.genesis.config().model;
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(bytes.len(), model.param_count as usize * 4);
    let params: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(params, state.params());
    assert_ne!(
        params,
        f.genesis.genesis.state().params(),
        "the model moved"
    );

    let layout: Value =
        serde_json::from_slice(&std::fs::read(f.root.join("model.f32.json")).unwrap()).unwrap();
    assert_eq!(layout["format"], "f32-le");
    assert_eq!(layout["param_count"], model.param_count);
    assert_eq!(layout["actor_params"], model.actor_params);
    assert_eq!(
        layout["critic_params"],
        model.param_count - model.actor_params
    );
    assert_eq!(layout["obs_dim"], model.obs_dim);
    assert_eq!(layout["hidden"], serde_json::json!(model.hidden));
    assert_eq!(
        layout["action"],
        serde_json::to_value(&model.action).unwrap()
    );
    assert_eq!(layout["block"], f.hashes[4].to_hex());
    assert_eq!(layout["height"], 4);
    assert_eq!(layout["model_root"], state.model_root().to_hex());
    assert_eq!(layout["bytes"], bytes.len());
}

/// Episode-weighted mean of a block's stat.
fn weighted(msgs: &[UpdateMsg], stat: fn(&UpdateStats) -> f32) -> f64 {
    let n: f64 = msgs.iter().map(|m| f64::from(m.stats().episodes)).sum();
    msgs.iter()
        .map(|m| f64::from(stat(&m.stats())) * f64::from(m.stats().episodes))
        .sum::<f64>()
        / n
}

#[test]
fn curve_has_a_row_per_block_and_writes_csv_and_svg() {
    let f = fixture();
    let (csv, svg) = (f.root.join("curve.csv"), f.root.join("curve.svg"));
    let rows = json(&f.dir_args(&[
        "curve",
        "--csv",
        csv.to_str().unwrap(),
        "--svg",
        svg.to_str().unwrap(),
    ]));
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), HEIGHT as usize);
    let mut total = 0;
    for (r, h) in rows.iter().zip(1usize..) {
        let msgs = &f.msgs[h];
        total += msgs.iter().map(UpdateMsg::samples).sum::<u64>();
        assert_eq!(r["height"], h);
        assert_eq!(r["updates"], msgs.len());
        assert_eq!(r["total_env_steps"], total);
        let ret = r["mean_return"].as_f64().unwrap();
        assert!((ret - weighted(msgs, |s| s.mean_return)).abs() < 1e-9);
        let succ = r["success_rate"].as_f64().unwrap();
        assert!((succ - weighted(msgs, |s| s.success_rate)).abs() < 1e-6);
        assert!((r["time_s"].as_f64().unwrap() - 0.3 * h as f64).abs() < 1e-9);
    }
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1 + HEIGHT as usize);
    assert!(lines[0].starts_with("height,time_s,"));
    let cells: Vec<&str> = lines[3].split(',').collect();
    assert_eq!(cells[0], "3");
    assert_eq!(cells[3], "1", "block 3 has 1 update");
    assert_eq!(cells[7].parse::<f64>().unwrap(), 3.0);
    let svg = std::fs::read_to_string(&svg).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("mean return per block"));
    assert!(svg.matches("<polyline").count() >= 2, "two curves drawn");
}

/// Rewrites the first stored chunk of `hash`'s value in `table` ("blocks": a byte inside
/// its first update vector; "states": one of its parameters) in a copy of the store.
fn flip_stored_byte(dir: &Path, table: &str, hash: &BlockHash) {
    use redb::ReadableTable;
    let def: redb::TableDefinition<'_, (&[u8; 32], u32), &[u8]> = redb::TableDefinition::new(table);
    let db = redb::Database::create(dir.join(swarm_chain::store::DB_FILE)).unwrap();
    let tx = db.begin_write().unwrap();
    {
        let mut t = tx.open_table(def).unwrap();
        let mut chunk = t
            .get((hash.as_bytes(), 0))
            .unwrap()
            .unwrap()
            .value()
            .to_vec();
        let at = chunk.len() / 2;
        chunk[at] ^= 0x40;
        t.insert((hash.as_bytes(), 0), chunk.as_slice()).unwrap();
    }
    tx.commit().unwrap();
}

#[test]
fn verify_says_ok_and_names_the_first_bad_block() {
    let f = fixture();
    let r = cli(&f.dir_args(&["verify"]));
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stdout.starts_with("ok, 6 blocks"), "{}", r.stdout);
    assert!(r.stdout.contains(&f.hashes[6].to_hex()));

    let bad = f.copy_data("corrupt");
    flip_stored_byte(&bad, "blocks", &f.hashes[4]);
    let args = f.args_in(&bad, &["verify"]);
    let r = cli(&args);
    assert_eq!(r.code, 2, "a bad chain exits 2: {}{}", r.stdout, r.stderr);
    assert!(
        r.stdout
            .starts_with(&format!("bad block at height 4 ({})", f.hashes[4])),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains("3 blocks before it verified"),
        "{}",
        r.stdout
    );
    let mut a = args;
    a.push("--json".into());
    let v: Value = serde_json::from_str(&cli(&a).stdout).unwrap();
    assert_eq!(v["ok"], false);
    assert_eq!(v["bad"]["height"], 4);
    assert_eq!(v["tip"], f.hashes[3].to_hex());
}

#[test]
fn verify_of_a_pruned_store_starts_from_its_anchor_and_says_so() {
    // 110 blocks keeping 64: the anchor is 32, the highest multiple of 32 at least 64
    // below the tip; bodies below the anchor's replay window are gone.
    let f = fixture_of(
        110,
        ChainOptions {
            keep_blocks: Some(64),
            ..ChainOptions::default()
        },
    );
    let v = json(&f.dir_args(&["verify"]));
    assert_eq!(v["ok"], true, "{v}");
    assert_eq!(v["from_height"], 32);
    assert_eq!(v["blocks"], 110);
    assert_eq!(v["tip"], f.hashes[110].to_hex());
    let text = ok(&f.dir_args(&["verify"]));
    assert!(
        text.starts_with("ok, 110 blocks") && text.contains("from the snapshot at height 32"),
        "{text}"
    );
    // The status says where the kept states begin; the curve still covers every block.
    assert_eq!(json(&f.dir_args(&["status"]))["anchor"], 32);
    let rows = json(&f.dir_args(&["curve"]));
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 110, "a row per block after genesis");
    assert_eq!(rows[4]["height"], 5, "pruned heights have their rows");
    assert_eq!(rows[4]["updates"], f.msgs[5].len());

    // The same through a running node's RPC.
    let server = serve(&f);
    let by_rpc = json(&rpc_args(&server.url, &["verify"]));
    assert_eq!(by_rpc, v);
    drop(server);

    // A stored anchor state that is not the one its header commits to is named.
    let bad = f.copy_data("bad-anchor");
    flip_stored_byte(&bad, "states", &f.hashes[32]);
    let args = f.args_in(&bad, &["verify"]);
    let r = cli(&args);
    assert_eq!(r.code, 2, "{}{}", r.stdout, r.stderr);
    assert!(
        r.stdout
            .starts_with(&format!("bad block at height 32 ({})", f.hashes[32]))
            && r.stdout.contains("model_root"),
        "{}",
        r.stdout
    );
}

#[test]
fn eval_matches_rl_evaluation_of_the_blocks_model() {
    let f = fixture();
    let e = json(&f.dir_args(&["eval", "5", "--episodes", "3", "--seed", "9"]));
    let chain = Chain::open(&f.data, f.genesis.genesis.clone()).unwrap();
    let params = chain.state_at(&f.hashes[5]).unwrap().unwrap().into_params();
    drop(chain);
    let g = &f.genesis;
    let policy = swarm_rl::policy::Policy::new(&g.spec, &g.model).unwrap();
    let mut env = swarm_rl::arm::ArmEnv::new(g.arm.clone()).unwrap();
    let want = swarm_rl::round::evaluate(&policy, &params, &mut env, 3, 9).unwrap();
    assert_eq!(e["block"], f.hashes[5].to_hex());
    assert_eq!(e["episodes"], 3);
    assert_eq!(e["seed"], 9);
    assert_eq!(
        e["success_rate"].as_f64().unwrap() as f32,
        want.success_rate
    );
    assert_eq!(e["mean_return"].as_f64().unwrap() as f32, want.mean_return);
    assert_eq!(e["mean_length"].as_f64().unwrap() as f32, want.mean_length);
    let text = ok(&f.dir_args(&["eval", "5", "--episodes", "3", "--seed", "9"]));
    assert!(
        text.contains("success rate") && text.contains("(seed 9)"),
        "{text}"
    );
}

#[test]
fn errors_name_what_was_not_found() {
    let f = fixture();
    let err = |args: &[String]| {
        let r = cli(args);
        assert_eq!(r.code, 1, "swarm-cli {args:?}: {}", r.stdout);
        assert!(r.stdout.is_empty());
        r.stderr.trim().to_owned()
    };
    assert_eq!(
        err(&f.dir_args(&["block", "99"])),
        "swarm-cli: block at height 99 not found"
    );
    let unknown = "ab".repeat(32);
    assert_eq!(
        err(&f.dir_args(&["block", &unknown])),
        format!("swarm-cli: block {unknown} not found")
    );
    assert!(err(&f.dir_args(&["msg", &unknown])).contains(&format!("message {unknown}")));
    assert!(err(&f.dir_args(&["eval", "7"])).contains("block at height 7 not found"));
    assert!(
        err(&f.dir_args(&["blocks", "--from", "9"]))
            .contains("height 9 (the tip is at 6) not found")
    );
    let missing = f.root.join("nothing-here");
    let e = err(&strs(&["--data-dir", missing.to_str().unwrap(), "status"]));
    assert!(
        e.contains("no chain store in") && e.contains("nothing-here"),
        "{e}"
    );
    assert!(err(&strs(&["status"])).contains("--rpc URL"));
    let e = err(&strs(&["--rpc", "127.0.0.1:9", "status"]));
    assert!(
        e.contains("RPC http://127.0.0.1:9") && e.contains("no answer"),
        "{e}"
    );

    // The genesis file defaults to ./genesis.json; another chain's genesis is named.
    let r = cli_in(Some(&f.root), &strs(&["--data-dir", "data", "head"]));
    assert_eq!(r.code, 0, "{}", r.stderr);
    let r = cli_in(Some(&f.data), &strs(&["--data-dir", ".", "head"]));
    assert_eq!(r.code, 1);
    assert!(
        r.stderr.contains("genesis.json") && r.stderr.contains("--genesis FILE"),
        "{}",
        r.stderr
    );
    let mut other = support::test_spec(0x207f_ffff);
    other.chain_name = "another-chain".to_owned();
    let other_dir = f.root.join("other");
    std::fs::create_dir_all(&other_dir).unwrap();
    let other_file = support::write_genesis(&other_dir, &other);
    let e = err(&strs(&[
        "--data-dir",
        f.data.to_str().unwrap(),
        "--genesis",
        other_file.to_str().unwrap(),
        "status",
    ]));
    assert!(
        e.contains("belongs to the chain with genesis") && e.contains("--genesis"),
        "{e}"
    );
}

#[test]
fn malformed_arguments_fail_at_parse_time() {
    use clap::Parser;
    use swarm_api::BlockId;
    use swarm_node::inspect::{Args, Command};
    let parse =
        |a: &[&str]| Args::try_parse_from(std::iter::once("swarm-cli").chain(a.iter().copied()));
    let a = parse(&["verify", "--data-dir", "d", "--json"]).unwrap();
    assert!(a.json && matches!(a.command, Command::Verify));
    assert_eq!(a.source.data_dir.as_deref(), Some(Path::new("d")));
    let a = parse(&["--rpc", "127.0.0.1:47200", "eval", "12"]).unwrap();
    assert_eq!(a.source.rpc.as_deref(), Some("http://127.0.0.1:47200"));
    match a.command {
        Command::Eval {
            id,
            episodes,
            seed,
            private_layers,
        } => {
            assert_eq!((id, episodes, seed), (BlockId::Height(12), 100, 0));
            assert_eq!(private_layers, None);
        }
        other => panic!("{other:?}"),
    }
    let msg = |a: &[&str]| parse(a).unwrap_err().to_string();
    assert!(msg(&["block", "xyz"]).contains("expected a height or a 64-hex-character"));
    assert!(msg(&["msg", "12"]).contains("12"));
    assert!(msg(&["eval", "1", "--episodes", "0"]).contains("from 1 to"));
    assert!(msg(&["--rpc", "https://x:1", "status"]).contains("plain HTTP"));
    assert!(msg(&["--rpc", "h:1", "--data-dir", "d", "status"]).contains("cannot be used with"));
    assert!(msg(&["model", "3"]).contains("--out"));
}
