//! Fuzz target: `SealedHeader` decoding never panics, and whatever it accepts re-encodes to the
//! same bytes (the codec is canonical). Limits are the tiny test genesis's.
#![no_main]

use libfuzzer_sys::fuzz_target;
use swarm_chain::encode::{Decode, DecodeLimits, Encode};
#[allow(unused_imports)]
use swarm_chain::{Block, CompactBlock, SealedHeader, Unchecked, UpdateMsg};

const LIMITS: DecodeLimits = DecodeLimits {
    param_count: 64,
    max_updates: 4,
    max_msg_bytes: 444,
    max_block_bytes: 1948,
    max_shares: 0,
    codec: swarm_chain::codec::UpdateCodec::F32,
};

fuzz_target!(|data: &[u8]| {
    if let Ok(v) = <SealedHeader>::decode(data, &LIMITS) {
        assert_eq!(v.encode(), data, "accepted a non-canonical encoding");
    }
});
