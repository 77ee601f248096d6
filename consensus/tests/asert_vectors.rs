//! Bitcoin Cash's aserti3-2d conformance vectors, run against this crate.
//!
//! The files in `tests/asert_vectors/` are the vectors Bitcoin Cash Node generated from
//! its C++ `CalculateASERT` (bchn-sw/qa-assets, `test_vectors/aserti3-2d`; mirrored at
//! download.bitcoincashnode.org/misc/data/asert/test_vectors), with BCH mainnet
//! parameters: 600 s spacing, 2-day half-life, pow limit `0x1d00ffff`. `run06` and
//! `run07` are their first iterations only (the files say how many). Each line gives a
//! block's height and time and the nBits ASERT computes for its child.
//!
//! Every vector is checked twice: against [`aserti3_2d`] in BCH's own units (seconds),
//! and through the chain's [`next_target`] in milliseconds with genesis as anchor, which
//! shows the unit change and the virtual-parent anchor mapping are exact.

#![allow(clippy::unwrap_used)] // test-data parsing: a malformed vector file should just fail the test

use std::num::NonZeroU64;
use std::path::Path;

use swarm_consensus::{Anchor, CompactTarget, DifficultyParams, Target, aserti3_2d, next_target};

const SPACING_S: u64 = 600;
const HALF_LIFE_S: u64 = 2 * 24 * 3600;
const POW_LIMIT: CompactTarget = CompactTarget(0x1d00_ffff);

struct Run {
    name: String,
    anchor_height: u64,
    anchor_parent_time: u64,
    anchor_bits: CompactTarget,
    /// (height, time, expected nBits of the child)
    rows: Vec<(u64, u64, CompactTarget)>,
}

fn hex_u32(s: &str) -> u32 {
    u32::from_str_radix(s.trim().trim_start_matches("0x"), 16).unwrap()
}

fn header_value<'a>(text: &'a str, key: &str) -> &'a str {
    text.lines()
        .find_map(|l| {
            l.strip_prefix("##")
                .and_then(|l| l.trim().strip_prefix(key))
        })
        .unwrap_or_else(|| panic!("missing header {key}"))
        .trim_start_matches(':')
        .trim()
}

fn load(path: &Path) -> Run {
    let text = std::fs::read_to_string(path).unwrap();
    let rows = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(f.len(), 4, "bad line {l:?}");
            (
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
                CompactTarget(hex_u32(f[3])),
            )
        })
        .collect();
    Run {
        name: path.file_name().unwrap().to_string_lossy().into_owned(),
        anchor_height: header_value(&text, "anchor height").parse().unwrap(),
        anchor_parent_time: header_value(&text, "anchor ancestor time").parse().unwrap(),
        anchor_bits: CompactTarget(hex_u32(header_value(&text, "anchor nBits"))),
        rows,
    }
}

fn runs() -> Vec<Run> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/asert_vectors");
    let mut paths: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    paths.iter().map(|p| load(p)).collect()
}

#[test]
fn bch_vectors_in_seconds() {
    let runs = runs();
    assert_eq!(runs.len(), 10, "vector files missing");
    let limit = Target::from_compact(POW_LIMIT).unwrap();
    let half_life = NonZeroU64::new(HALF_LIFE_S).unwrap();
    let mut checked = 0;
    for run in &runs {
        let anchor = Target::from_compact(run.anchor_bits).unwrap();
        for &(height, time, expected) in &run.rows {
            let time_diff = i128::from(time) - i128::from(run.anchor_parent_time);
            let height_diff = height - run.anchor_height;
            let got = aserti3_2d(
                &anchor,
                SPACING_S,
                time_diff,
                height_diff,
                &limit,
                half_life,
            );
            assert_eq!(
                got.to_compact(),
                expected,
                "{} at height {height}, time {time}",
                run.name
            );
            checked += 1;
        }
    }
    assert!(checked >= 1400, "only {checked} vectors");
}

#[test]
fn bch_vectors_through_next_target_in_ms() {
    let p = DifficultyParams::new(SPACING_S * 1000, HALF_LIFE_S * 1000, POW_LIMIT).unwrap();
    for run in runs() {
        // Our anchor is the block itself (height 0 in our numbering); BCH's clock starts
        // at its parent, one spacing earlier.
        let anchor = Anchor {
            target: Target::from_compact(run.anchor_bits).unwrap(),
            timestamp_ms: run.anchor_parent_time * 1000 + p.target_block_ms(),
        };
        for &(height, time, expected) in &run.rows {
            let got = next_target(&p, &anchor, height - run.anchor_height, time * 1000);
            assert_eq!(
                got, expected,
                "{} at height {height}, time {time}",
                run.name
            );
        }
    }
}
