//! Run-time choice of the vector unit for the hot loops, in one place.
//!
//! [`dispatched!`] wraps a function body that is written as plain loops over
//! `LANES` (and always inlines the kernels it calls): the body is compiled three
//! times, for AVX-512F with FMA, for AVX2 with FMA and for the baseline target, and
//! the wrapper picks the widest variant the CPU supports at run time. The kernels
//! write every fused multiply-add they want as `f64::mul_add` (exactly rounded:
//! the FMA instruction where the variant has it, libm's software fma in the
//! baseline build) and never reassociate (Rust never contracts `a * b + c` on its
//! own), so every variant computes the same bits; only the speed differs.

/// Defines `fn $name(args) -> ret { body }` whose body runs in the widest compiled
/// variant the CPU supports. Arguments must be plain (no generic parameters, no `impl`).
macro_rules! dispatched {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn generic($($arg: $ty),*) $(-> $ret)? $body

            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,fma")]
                unsafe fn avx512($($arg: $ty),*) $(-> $ret)? {
                    generic($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    generic($($arg),*)
                }
                let fma = std::arch::is_x86_feature_detected!("fma");
                if fma && std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU supports the features the variant is compiled for.
                    return unsafe { avx512($($arg),*) };
                }
                if fma && std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            generic($($arg),*)
        }
    };
}

pub(crate) use dispatched;

#[cfg(test)]
mod tests {
    use crate::antenna::{pattern_lanes, LANES};

    dispatched! {
        fn patterns(n: u32, cx: &[f64; LANES], cy: &[f64; LANES]) -> [f64; LANES] {
            pattern_lanes(n, cx, cy)
        }
    }

    #[test]
    fn every_variant_computes_the_same_bits() {
        // the dispatched variant against the baseline build of the same kernel
        let cx: [f64; LANES] = std::array::from_fn(|l| (l as f64 * 0.37).sin());
        let cy: [f64; LANES] = std::array::from_fn(|l| (l as f64 * 0.91).cos() * 0.3);
        for n in [1u32, 2, 7, 20, 64] {
            let want = pattern_lanes(n, &cx, &cy);
            assert_eq!(patterns(n, &cx, &cy), want, "n = {n}");
        }
    }
}
