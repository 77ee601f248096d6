//! Hash rate of the midstate nonce search against plain sha256d of 80-byte inputs.
//!
//! Both run single-threaded on the same core over the same number of nonces per
//! iteration; criterion's `thrpt` line is the hash rate (elements = hashes). The ratio
//! search / raw is the figure to watch: the midstate search must reach at least 0.9 of
//! raw sha256d's rate.
//!
//! Run: `cargo bench -p swarm-consensus --bench pow -- --quick`

use std::hint::black_box;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sha2::{Digest, Sha256};
use swarm_consensus::{HEADER_LEN, SearchOutcome, Target, search};

/// Nonces per measured iteration.
const BATCH: u64 = 1 << 16;

fn bench_pow(c: &mut Criterion) {
    let mut group = c.benchmark_group("sha256d");
    group
        .throughput(Throughput::Elements(BATCH))
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .sample_size(20);

    // A target of 1 is (all but) never met, so every iteration hashes the whole batch.
    let template: [u8; HEADER_LEN] = std::array::from_fn(|i| i.to_le_bytes()[0]);
    let cancel = AtomicBool::new(false);
    let mut start = 0_u64;
    group.bench_function("search_midstate_168B", |b| {
        b.iter(|| {
            let outcome = search(
                black_box(&template),
                start..start + BATCH,
                &Target::MIN,
                &cancel,
            );
            start += BATCH;
            assert!(matches!(outcome, SearchOutcome::Exhausted { tried: BATCH }));
        });
    });

    let mut header = [0_u8; 80];
    group.bench_function("raw_sha256d_80B", |b| {
        b.iter(|| {
            let mut acc = 0_u8;
            for nonce in 0..BATCH {
                header[72..80].copy_from_slice(&nonce.to_le_bytes());
                let hash = Sha256::digest(Sha256::digest(black_box(&header)));
                acc ^= hash[0];
            }
            black_box(acc)
        });
    });
    group.finish();
}

criterion_group!(benches, bench_pow);
criterion_main!(benches);
