//! Fuzz target: `ModelState` decoding (what snapshot sync and the store read back) never
//! panics, and whatever it accepts re-encodes to the same bytes (the codec is canonical),
//! for a model of 64 parameters (the tiny test genesis's).
#![no_main]

use libfuzzer_sys::fuzz_target;
use swarm_chain::state::ModelState;

fuzz_target!(|data: &[u8]| {
    if let Ok(s) = ModelState::decode(data, 64) {
        assert_eq!(s.encode(), data, "accepted a non-canonical encoding");
    }
});
