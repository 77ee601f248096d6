//! Fuzz target: `UpdateMsg` decoding under the rand-k codec never panics, and whatever it
//! accepts re-encodes to the same bytes. Limits are the tiny genesis's with
//! `{"kind":"rand_k","k":8,"chunk":4}` (chain/tests/codec.rs checks they match).
#![no_main]

use libfuzzer_sys::fuzz_target;
use swarm_chain::UpdateMsg;
use swarm_chain::codec::UpdateCodec;
use swarm_chain::encode::{Decode, DecodeLimits, Encode};

const LIMITS: DecodeLimits = DecodeLimits {
    param_count: 64,
    max_updates: 4,
    max_msg_bytes: 444,
    max_block_bytes: 1948,
    max_shares: 0,
    codec: UpdateCodec::RandK { k: 8, chunk: 4 },
};

fuzz_target!(|data: &[u8]| {
    if let Ok(v) = <UpdateMsg>::decode(data, &LIMITS) {
        assert_eq!(v.encode(), data, "accepted a non-canonical encoding");
    }
});
