//! Block store throughput with full-size blocks (8 updates x 71 000 f32, Adam state):
//! inserting through `Chain::accept_block` (validation + one durable write transaction),
//! the store's commit alone, and reading a range of blocks back
//! (`cargo bench -p swarm-chain --bench store -- --quick`).

#![allow(clippy::unwrap_used, unreachable_pub)]

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use swarm_chain::aggregate::AggregationRule;
use swarm_chain::blocktree::Chain;
use swarm_chain::store::{BestChange, Commit, GenesisInit, IndexRecord, Store};
use swarm_chain::testkit::{NOW, adam, genesis_dim, mine_with};
use swarm_chain::{Block, Genesis, validate_block};

const DIM: usize = 71_000;
const BLOCKS: usize = 8;

fn bench(c: &mut Criterion) {
    let g: Genesis = genesis_dim("bench", AggregationRule::Mean, adam(), DIM);
    let src_dir = tempfile::tempdir().unwrap();
    let mut src = Chain::open(src_dir.path(), g.clone()).unwrap();
    let mut blocks: Vec<Block> = Vec::new();
    for seed in 0..BLOCKS as u64 {
        let b = mine_with(&src, src.tip().hash, seed, 8);
        src.accept_block(b.clone(), NOW).unwrap();
        blocks.push(b);
    }
    let checked: Vec<_> = blocks
        .iter()
        .map(|b| {
            let v = validate_block(&g, &src, b.clone(), NOW).unwrap();
            let record = IndexRecord {
                header: *v.block.header(),
                work: src.work_of(&b.hash()).unwrap(),
                seen: b.header().height,
            };
            (v, record)
        })
        .collect();

    let mut group = c.benchmark_group("store");
    group.sample_size(10);
    group.throughput(Throughput::Elements(BLOCKS as u64));
    group.bench_function("accept_block_8x71000", |bch| {
        bch.iter_batched(
            || {
                let dir = tempfile::tempdir().unwrap();
                let chain = Chain::open(dir.path(), g.clone()).unwrap();
                (dir, chain, blocks.clone())
            },
            |(dir, mut chain, blocks)| {
                for b in blocks {
                    chain.accept_block(b, NOW).unwrap();
                }
                (dir, chain)
            },
            BatchSize::PerIteration,
        );
    });
    group.bench_function("commit_8x71000", |bch| {
        bch.iter_batched(
            || {
                let dir = tempfile::tempdir().unwrap();
                let gb = g.block();
                let init = GenesisInit {
                    block: &gb,
                    work: src.work_of(&g.header().hash()).unwrap(),
                    state: g.state(),
                    limits: g.decode_limits(),
                };
                let store = Store::open(dir.path(), init).unwrap();
                (dir, store)
            },
            |(dir, store)| {
                let mut prev = g.header().hash();
                for (v, record) in &checked {
                    let hash = v.block.hash();
                    let height = record.header.height;
                    let commit = Commit {
                        block: Some((&v.block, *record)),
                        put_states: vec![(hash, &v.state)],
                        drop_states: if height > 1 { vec![prev] } else { vec![] },
                        best: Some(BestChange {
                            truncate_above: height - 1,
                            connect: vec![(height, hash)],
                            tip: hash,
                        }),
                        prune: None,
                    };
                    store.commit(&commit).unwrap();
                    prev = hash;
                }
                (dir, store)
            },
            BatchSize::PerIteration,
        );
    });
    group.bench_function("read_block_range_8x71000", |bch| {
        bch.iter(|| src.block_range(1, BLOCKS).unwrap());
    });
    group.bench_function("read_block_bytes_range_8x71000", |bch| {
        bch.iter(|| {
            (1..=BLOCKS as u64)
                .map(|h| {
                    src.block_bytes(&src.best_hash(h).unwrap())
                        .unwrap()
                        .unwrap()
                        .len()
                })
                .sum::<usize>()
        });
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
