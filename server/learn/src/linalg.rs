//! Small dense helpers on flat row-major buffers, used in the hot loops of EM
//! and GMR (dimensions are tiny: 1 + D <= 4), so that no heap allocation
//! happens per sample.

/// ln(2 pi).
pub(crate) const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// In-place Cholesky factorisation of the symmetric `d x d` matrix `a`
/// (row-major); on success the lower triangle holds L with `a = L L^T` and the
/// strict upper triangle is zeroed. Returns `false` if `a` is not (numerically)
/// positive definite.
pub(crate) fn cholesky_in_place(a: &mut [f64], d: usize) -> bool {
    for j in 0..d {
        let mut s = a[j * d + j];
        for k in 0..j {
            s -= a[j * d + k] * a[j * d + k];
        }
        if s <= 0.0 || !s.is_finite() {
            return false;
        }
        let ljj = s.sqrt();
        a[j * d + j] = ljj;
        for i in (j + 1)..d {
            let mut s = a[i * d + j];
            for k in 0..j {
                s -= a[i * d + k] * a[j * d + k];
            }
            a[i * d + j] = s / ljj;
        }
        for i in 0..j {
            a[i * d + j] = 0.0;
        }
    }
    true
}

/// log |A| from its Cholesky factor L.
pub(crate) fn chol_logdet(l: &[f64], d: usize) -> f64 {
    (0..d).map(|i| l[i * d + i].ln()).sum::<f64>() * 2.0
}

/// Solves `L z = b` in place (forward substitution), `b` becomes `z`.
#[inline]
pub(crate) fn forward_solve(l: &[f64], d: usize, b: &mut [f64]) {
    for i in 0..d {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * d + k] * b[k];
        }
        b[i] = s / l[i * d + i];
    }
}

/// Solves `L^T z = b` in place (back substitution).
#[inline]
pub(crate) fn backward_solve(l: &[f64], d: usize, b: &mut [f64]) {
    for i in (0..d).rev() {
        let mut s = b[i];
        for k in (i + 1)..d {
            s -= l[k * d + i] * b[k];
        }
        b[i] = s / l[i * d + i];
    }
}

/// Squared Mahalanobis distance `(x - mu)^T A^{-1} (x - mu)` given the
/// Cholesky factor L of A; `scratch` has length >= d.
#[inline]
pub(crate) fn mahalanobis_sq(
    l: &[f64],
    d: usize,
    x: &[f64],
    mu: &[f64],
    scratch: &mut [f64],
) -> f64 {
    let z = &mut scratch[..d];
    for i in 0..d {
        z[i] = x[i] - mu[i];
    }
    forward_solve(l, d, z);
    z.iter().map(|v| v * v).sum()
}

/// log-sum-exp of a slice (returns -inf for an empty slice or all -inf).
#[inline]
pub(crate) fn log_sum_exp(v: &[f64]) -> f64 {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return m;
    }
    if m == f64::INFINITY {
        return m;
    }
    m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
}

/// `exp(x)` for `x <= 0` (the shifted arguments of log-sum-exp), branch-free
/// so that loops over it vectorise: Cody-Waite reduction `x = n ln 2 + r`,
/// `|r| <= ln 2 / 2`, and the rational approximation of Cephes' `exp`
/// (`e^r = 1 + 2 r P(r^2) / (Q(r^2) - r P(r^2))`), relative error below
/// 4e-16 (tested against `f64::exp`). Returns 0 below -708 (where `e^x`
/// underflows to subnormals that cannot change a sum containing 1), `NaN`
/// for `NaN`.
#[inline(always)]
pub(crate) fn exp_nonpos(x: f64) -> f64 {
    exp_nonpos_with::<false>(x)
}

/// `a * b + c`, fused (one rounding, [`f64::mul_add`]) when `FMA`.
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// [`exp_nonpos`] with its products and sums fused (`FMA`) or not; the
/// unfused form is [`exp_nonpos`] itself. Fused, it is for code compiled
/// with FMA instructions (elsewhere `f64::mul_add` is a libm call).
#[inline(always)]
pub(crate) fn exp_nonpos_with<const FMA: bool>(x: f64) -> f64 {
    const C1: f64 = 6.931_457_519_531_25e-1;
    const C2: f64 = 1.428_606_820_309_417_232_12e-6;
    const P0: f64 = 1.261_771_930_748_105_908_78e-4;
    const P1: f64 = 3.029_944_077_074_419_613_00e-2;
    const P2: f64 = 9.999_999_999_999_999_999_10e-1;
    const Q0: f64 = 3.001_985_051_386_644_550_42e-6;
    const Q1: f64 = 2.524_483_403_496_841_041_92e-3;
    const Q2: f64 = 2.272_655_482_081_550_287_66e-1;
    const Q3: f64 = 2.000_000_000_000_000_000_09;
    // 1.5 * 2^52: adding it rounds to an integer held in the low mantissa bits.
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    let xc = if x < -708.0 { -708.0 } else { x };
    let t = madd::<FMA>(xc, std::f64::consts::LOG2_E, MAGIC);
    let nf = t - MAGIC;
    let ni = (t.to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64);
    // `xc - nf C1 - nf C2`, written as additions of `(-nf) C`.
    let r = madd::<FMA>(-nf, C2, madd::<FMA>(-nf, C1, xc));
    let rr = r * r;
    let px = r * madd::<FMA>(madd::<FMA>(P0, rr, P1), rr, P2);
    let qx = madd::<FMA>(madd::<FMA>(madd::<FMA>(Q0, rr, Q1), rr, Q2), rr, Q3);
    let e = madd::<FMA>(2.0, px / (qx - px), 1.0);
    let scale = f64::from_bits((ni.wrapping_add(1023) as u64) << 52);
    if x < -708.0 { 0.0 } else { e * scale }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = 0.0;
        while x > -708.0 {
            let (a, b) = (exp_nonpos(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
            x -= 0.000_737_1;
        }
        for x in [0.0, -1e-300, -1e-17, -0.5 * std::f64::consts::LN_2, -707.9] {
            let (a, b) = (exp_nonpos(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 4e-16, "max relative error {worst:e}");
        assert_eq!(exp_nonpos(0.0), 1.0);
        assert_eq!(exp_nonpos(-800.0), 0.0);
        assert_eq!(exp_nonpos(f64::NEG_INFINITY), 0.0);
        assert!(exp_nonpos(f64::NAN).is_nan());
    }

    #[test]
    fn fused_fast_exp_is_accurate() {
        // `f64::mul_add` rounds once, as the FMA instructions of the AVX2 pass do.
        let mut worst = 0.0f64;
        let mut x = 0.0;
        while x > -708.0 {
            let (a, b) = (exp_nonpos_with::<true>(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
            x -= 0.000_737_1;
        }
        assert!(worst < 4e-16, "max relative error {worst:e}");
        assert_eq!(exp_nonpos_with::<true>(0.0), 1.0);
        assert_eq!(exp_nonpos_with::<true>(-800.0), 0.0);
        assert!(exp_nonpos_with::<true>(f64::NAN).is_nan());
    }

    #[test]
    fn cholesky_solves() {
        let mut a = vec![4.0, 2.0, 0.6, 2.0, 5.0, 1.0, 0.6, 1.0, 3.0];
        let orig = a.clone();
        assert!(cholesky_in_place(&mut a, 3));
        // L L^T == A
        for i in 0..3 {
            for j in 0..3 {
                let s: f64 = (0..3).map(|k| a[i * 3 + k] * a[j * 3 + k]).sum();
                assert!((s - orig[i * 3 + j]).abs() < 1e-12);
            }
        }
        let mut b = vec![1.0, 2.0, 3.0];
        forward_solve(&a, 3, &mut b);
        backward_solve(&a, 3, &mut b);
        for i in 0..3 {
            let s: f64 = (0..3).map(|k| orig[i * 3 + k] * b[k]).sum();
            assert!((s - [1.0, 2.0, 3.0][i]).abs() < 1e-12);
        }
        let mut bad = vec![1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky_in_place(&mut bad, 2));
    }

    #[test]
    fn lse_is_stable() {
        assert!((log_sum_exp(&[-1000.0, -1000.0]) - (-1000.0 + 2f64.ln())).abs() < 1e-12);
        assert_eq!(log_sum_exp(&[]), f64::NEG_INFINITY);
    }
}
