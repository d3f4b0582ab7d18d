//! The semi-implicit period loop compiled for the model features and the CPU at hand.
//!
//! - For the default model features ([`super::circuit::Circuit::default_features`]: spool
//!   shuttle, no flow ripple, constant β, stiction) the loop is compiled once more without
//!   their run-time checks.
//! - On x86-64 CPUs with the x86-64-v3 instruction set it is compiled once more for it, without
//!   FMA: the three-operand (VEX) forms of the scalar double instructions and BMI save the
//!   register copies of the two-operand SSE2 forms. Only the encoding differs: Rust never fuses
//!   a multiply and an add, so the results are bitwise those of the baseline loop (tested).

use super::{Period, Plant};

/// The CPU can run the loop compiled for x86-64-v3 ([`Plant::semi_implicit_period_vex`]).
pub(crate) fn vex_encoding() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("bmi2")
            && std::arch::is_x86_feature_detected!("lzcnt")
            && std::arch::is_x86_feature_detected!("movbe")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

impl Plant {
    /// The period loop of the default scheme, in the variant compiled for the model features
    /// and the CPU at hand.
    #[allow(unsafe_code)]
    pub(crate) fn semi_implicit_period(&self, period: Period<'_>) {
        let default = self.circuit.default_features();
        #[cfg(target_arch = "x86_64")]
        if self.vex_encoding {
            // SAFETY: `vex_encoding` detected every CPU feature the loop is compiled for.
            return unsafe {
                if default {
                    self.semi_implicit_period_vex::<true>(period)
                } else {
                    self.semi_implicit_period_vex::<false>(period)
                }
            };
        }
        if default {
            self.semi_implicit_period_baseline::<true>(period)
        } else {
            self.semi_implicit_period_baseline::<false>(period)
        }
    }

    /// The period loop for the baseline instruction set of the target.
    #[inline(never)]
    pub(crate) fn semi_implicit_period_baseline<const DEFAULT: bool>(&self, period: Period<'_>) {
        self.semi_implicit_loop::<DEFAULT>(period)
    }

    /// The period loop compiled for x86-64-v3 without FMA (see the module docs).
    ///
    /// Callers must have checked the CPU features ([`vex_encoding`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,avx2,bmi1,bmi2,lzcnt,movbe")]
    #[inline(never)]
    pub(crate) fn semi_implicit_period_vex<const DEFAULT: bool>(&self, period: Period<'_>) {
        self.semi_implicit_loop::<DEFAULT>(period)
    }
}
