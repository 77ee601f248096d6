//! Flush-to-zero / denormals-are-zero for training threads.
//!
//! Where it sits: [`crate::round::Worker::run_round`] and [`crate::round::evaluate`] hold a
//! [`FlushDenormals`] guard while they compute. Gradients and Adam moments that decay
//! into subnormal floats can make every multiply take a slow micro-coded path
//! (DESIGN.md §8 saw PyTorch run 2x slower); treating them as zero costs nothing in
//! learning quality.
//!
//! The setting is per thread (x86_64 MXCSR bits FTZ = 15 and DAZ = 6) and changes the
//! results of float arithmetic, so it MUST NOT be active on a thread that aggregates or
//! applies updates for the chain: consensus arithmetic needs exact IEEE semantics. The
//! guard restores the previous value on drop, and is `!Send` so it cannot leak to
//! another thread. On other architectures it does nothing.
#![allow(unsafe_code)]

use std::marker::PhantomData;

/// While alive, subnormal inputs and results are treated as zero on this thread.
#[derive(Debug)]
#[must_use = "the mode is restored when the guard is dropped"]
pub struct FlushDenormals {
    #[cfg(target_arch = "x86_64")]
    old: u32,
    /// Not `Send`: the mode belongs to the thread that set it.
    _thread: PhantomData<*const ()>,
}

#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);

impl FlushDenormals {
    /// Turns on FTZ and DAZ for this thread until the guard drops.
    pub fn enable() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            let old = read_mxcsr();
            write_mxcsr(old | FTZ_DAZ);
            Self {
                old,
                _thread: PhantomData,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            Self {
                _thread: PhantomData,
            }
        }
    }
}

impl Drop for FlushDenormals {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        write_mxcsr(self.old);
    }
}

#[cfg(target_arch = "x86_64")]
fn read_mxcsr() -> u32 {
    let mut v: u32 = 0;
    // SAFETY: `stmxcsr` stores the 32-bit MXCSR register to the given address, which is a
    // valid, aligned, writable u32 on our stack. SSE is part of the x86_64 baseline.
    unsafe {
        std::arch::asm!("stmxcsr [{}]", in(reg) &raw mut v, options(nostack, preserves_flags));
    }
    v
}

#[cfg(target_arch = "x86_64")]
fn write_mxcsr(v: u32) {
    // SAFETY: `ldmxcsr` loads MXCSR from a valid, aligned u32. The values written are the
    // thread's own previous value or it with the FTZ/DAZ bits set, both valid settings
    // (no reserved bits are set), so no #GP can occur.
    unsafe {
        std::arch::asm!("ldmxcsr [{}]", in(reg) &raw const v, options(nostack, readonly, preserves_flags));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flushes_subnormals_while_held_and_restores_after() {
        let tiny = std::hint::black_box(f32::MIN_POSITIVE);
        let half = std::hint::black_box(0.5_f32);
        assert!((tiny * half).is_subnormal());
        {
            let _g = FlushDenormals::enable();
            let r = std::hint::black_box(tiny) * std::hint::black_box(half);
            if cfg!(target_arch = "x86_64") {
                assert_eq!(r, 0.0);
            }
        }
        assert!((std::hint::black_box(tiny) * std::hint::black_box(half)).is_subnormal());
    }
}
