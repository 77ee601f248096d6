//! Which implementation of the matrix products this process runs, chosen once.
//!
//! Training is not bit-identical across CPUs: the own AVX-512 kernel contracts
//! `a * b + c` into FMA and `matrixmultiply` sums in its own order, so a run on a machine
//! with AVX-512 follows another trajectory than the same seed elsewhere. Learning checks
//! must hold on both paths, so both must be reachable on any machine:
//!
//! - `SWARM_RL_KERNEL=portable` forces `matrixmultiply` (what CPUs without AVX-512F run);
//! - `SWARM_RL_KERNEL=avx512-model` runs [`super::model`], a portable bit-exact model of
//!   the AVX-512 kernel (the same fused multiply-adds in the same order), so a machine
//!   without AVX-512 reproduces an AVX-512 machine's training bit for bit (slower where
//!   the CPU lacks FMA);
//! - anything else, or unset: the AVX-512 kernel where the CPU has AVX-512F, otherwise
//!   `matrixmultiply`.

use std::sync::OnceLock;

/// The environment variable that overrides the run-time dispatch.
pub const ENV_VAR: &str = "SWARM_RL_KERNEL";

/// An implementation of the products behind [`super::gemm_abt`] and its siblings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// The own packing-free AVX-512F kernel ([`super::fast`]).
    Avx512,
    /// The bit-exact portable model of [`Kernel::Avx512`] ([`super::model`]).
    Avx512Model,
    /// `matrixmultiply::sgemm` ([`super::reference`]).
    Portable,
}

impl Kernel {
    /// The name `SWARM_RL_KERNEL` takes for this kernel (`avx512` is what the default
    /// dispatch picks on an AVX-512 CPU).
    pub fn name(self) -> &'static str {
        match self {
            Self::Avx512 => "avx512",
            Self::Avx512Model => "avx512-model",
            Self::Portable => "portable",
        }
    }

    /// The kernel for an override value and the CPU's AVX-512F support.
    pub fn choose(requested: Option<&str>, cpu_has_avx512: bool) -> Self {
        match requested {
            Some("portable") => Self::Portable,
            Some("avx512-model") => Self::Avx512Model,
            _ if cpu_has_avx512 => Self::Avx512,
            _ => Self::Portable,
        }
    }
}

/// The kernel this process uses, read from [`ENV_VAR`] and the CPU on first use.
pub fn selected() -> Kernel {
    static SELECTED: OnceLock<Kernel> = OnceLock::new();
    *SELECTED.get_or_init(|| {
        let requested = std::env::var(ENV_VAR).ok();
        Kernel::choose(requested.as_deref(), cpu_has_avx512())
    })
}

/// Whether this CPU can run the AVX-512 kernel.
pub fn cpu_has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx512f");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_two_names_override_the_cpu_dispatch() {
        for cpu in [false, true] {
            assert_eq!(Kernel::choose(Some("portable"), cpu), Kernel::Portable);
            assert_eq!(
                Kernel::choose(Some("avx512-model"), cpu),
                Kernel::Avx512Model
            );
            let default = if cpu {
                Kernel::Avx512
            } else {
                Kernel::Portable
            };
            for other in [
                None,
                Some(""),
                Some("avx512"),
                Some("PORTABLE"),
                Some("fast"),
            ] {
                assert_eq!(Kernel::choose(other, cpu), default, "{other:?}");
            }
        }
    }
}
