//! Forward-mode dual numbers `a + b·ε` (ε² = 0) and the [`Real`] scalar trait the dynamics passes are
//! generic over.
//!
//! Evaluating a smooth function `f` on `x + ẋ·ε` yields `f(x) + f′(x)·ẋ·ε`: the tangent part is the exact
//! directional derivative (no truncation error), so one RNEA pass over duals gives τ and δτ together.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

/// The scalar operations the kinematics and dynamics passes need; implemented for `f64`, [`Dual`] and
/// (inside the crate) four-sample lanes for batched passes.
pub trait Real:
    Copy
    + Debug
    + Default
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
    + Mul<f64, Output = Self>
    + AddAssign
    + SubAssign
{
    /// A constant (zero tangent).
    fn constant(value: f64) -> Self;
    /// `(sin x, cos x)`.
    fn sin_cos(self) -> (Self, Self);
    /// The real (value) part.
    fn value(self) -> f64;
    /// `(sin x, cos x)` by [`sin_cos_poly`] (lane by lane, value part for [`Dual`]): the joint
    /// rotations of the inverse-dynamics pass, where four samples' angles go through one vector
    /// evaluation instead of four library calls.
    fn sin_cos_poly(self) -> (Self, Self);
}

/// Largest |x| (rad) [`sin_cos_poly`] evaluates itself; beyond it, `f64::sin_cos`.
pub const SIN_COS_POLY_MAX: f64 = 1.0e5;

/// `π/2` to 33 significant bits, so that `n · P1` is exact for `|n| < 2²⁰`.
const HALF_PI_HI: f64 = f64::from_bits(0x3FF9_21FB_5440_0000);
/// `π/2 − HALF_PI_HI` rounded to `f64` (the remaining error, 3.5·10⁻²⁷, is below every use here).
const HALF_PI_LO: f64 = f64::from_bits(0x3DD0_B461_1A62_6331);

/// `(sin x, cos x)` within about one ulp of the correctly rounded values, without branches for
/// `|x| ≤ SIN_COS_POLY_MAX` (larger or non-finite `x`: `f64::sin_cos`).
///
/// Reduction: `n = round(x · 2/π)` (by adding and subtracting 1.5·2⁵², exact for these `x`),
/// `r = (x − n·P₁) − n·P₂` with `P₁ + P₂ = π/2` (two-part Cody–Waite: `n·P₁` and the first difference
/// are exact), `|r| ≤ π/4`. Then the Taylor series of `sin r` to r¹⁷ and of `cos r` to r¹⁸ (truncation
/// below 10⁻¹⁹ at π/4) and the quadrant `n mod 4` picks and signs them. The same function runs on
/// one `f64` and on each lane of a batch, so both give the same bits.
#[inline(always)]
pub fn sin_cos_poly(x: f64) -> (f64, f64) {
    if x.abs() <= SIN_COS_POLY_MAX {
        sin_cos_reduced(x)
    } else {
        x.sin_cos()
    }
}

/// The branch-free body of [`sin_cos_poly`], valid for `|x| ≤ SIN_COS_POLY_MAX`.
#[inline(always)]
fn sin_cos_reduced(x: f64) -> (f64, f64) {
    const ROUND: f64 = 6_755_399_441_055_744.0; // 1.5 · 2⁵²: adding it rounds to an integer
    const S3: f64 = -1.0 / 6.0;
    const S5: f64 = 1.0 / 120.0;
    const S7: f64 = -1.0 / 5_040.0;
    const S9: f64 = 1.0 / 362_880.0;
    const S11: f64 = -1.0 / 39_916_800.0;
    const S13: f64 = 1.0 / 6_227_020_800.0;
    const S15: f64 = -1.0 / 1_307_674_368_000.0;
    const S17: f64 = 1.0 / 355_687_428_096_000.0;
    const C4: f64 = 1.0 / 24.0;
    const C6: f64 = -1.0 / 720.0;
    const C8: f64 = 1.0 / 40_320.0;
    const C10: f64 = -1.0 / 3_628_800.0;
    const C12: f64 = 1.0 / 479_001_600.0;
    const C14: f64 = -1.0 / 87_178_291_200.0;
    const C16: f64 = 1.0 / 20_922_789_888_000.0;
    const C18: f64 = -1.0 / 6_402_373_705_728_000.0;
    let t = x * std::f64::consts::FRAC_2_PI + ROUND;
    let n = t - ROUND;
    // the integer n sits in the low mantissa bits of t (1.5·2⁵² is a multiple of 4)
    let quadrant = t.to_bits() & 3;
    let r = (x - n * HALF_PI_HI) - n * HALF_PI_LO;
    let z = r * r;
    let sp = S3 + z * (S5 + z * (S7 + z * (S9 + z * (S11 + z * (S13 + z * (S15 + z * S17))))));
    let sin_r = r + r * z * sp;
    let cp = C4 + z * (C6 + z * (C8 + z * (C10 + z * (C12 + z * (C14 + z * (C16 + z * C18))))));
    let cos_r = (1.0 - 0.5 * z) + z * z * cp;
    // odd quadrants swap sine and cosine; quadrants 2, 3 negate the sine, 1, 2 the cosine
    let swap = 0u64.wrapping_sub(quadrant & 1);
    let (sb, cb) = (sin_r.to_bits(), cos_r.to_bits());
    let sin_bits = (sb & !swap) | (cb & swap);
    let cos_bits = (cb & !swap) | (sb & swap);
    (
        f64::from_bits(sin_bits ^ ((quadrant & 2) << 62)),
        f64::from_bits(cos_bits ^ (((quadrant + 1) & 2) << 62)),
    )
}

impl Real for f64 {
    #[inline(always)]
    fn constant(value: f64) -> Self {
        value
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self
    }
    #[inline(always)]
    fn sin_cos_poly(self) -> (Self, Self) {
        sin_cos_poly(self)
    }
}

/// A dual number `re + eps·ε` with ε² = 0: `eps` carries the directional derivative of `re`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Dual {
    /// The value.
    pub re: f64,
    /// The tangent (directional derivative of the value).
    pub eps: f64,
}

impl Dual {
    /// A dual number with value `re` and tangent `eps`.
    #[inline(always)]
    pub const fn new(re: f64, eps: f64) -> Self {
        Self { re, eps }
    }
}

impl Add for Dual {
    type Output = Dual;
    #[inline(always)]
    fn add(self, o: Dual) -> Dual {
        Dual::new(self.re + o.re, self.eps + o.eps)
    }
}

impl Sub for Dual {
    type Output = Dual;
    #[inline(always)]
    fn sub(self, o: Dual) -> Dual {
        Dual::new(self.re - o.re, self.eps - o.eps)
    }
}

impl Mul for Dual {
    type Output = Dual;
    #[inline(always)]
    fn mul(self, o: Dual) -> Dual {
        Dual::new(self.re * o.re, self.re * o.eps + self.eps * o.re)
    }
}

impl Mul<f64> for Dual {
    type Output = Dual;
    #[inline(always)]
    fn mul(self, k: f64) -> Dual {
        Dual::new(self.re * k, self.eps * k)
    }
}

impl Neg for Dual {
    type Output = Dual;
    #[inline(always)]
    fn neg(self) -> Dual {
        Dual::new(-self.re, -self.eps)
    }
}

impl AddAssign for Dual {
    #[inline(always)]
    fn add_assign(&mut self, o: Dual) {
        self.re += o.re;
        self.eps += o.eps;
    }
}

impl SubAssign for Dual {
    #[inline(always)]
    fn sub_assign(&mut self, o: Dual) {
        self.re -= o.re;
        self.eps -= o.eps;
    }
}

impl Real for Dual {
    #[inline(always)]
    fn constant(value: f64) -> Self {
        Dual::new(value, 0.0)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        (Dual::new(s, c * self.eps), Dual::new(c, -s * self.eps))
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn sin_cos_poly(self) -> (Self, Self) {
        let (s, c) = sin_cos_poly(self.re);
        (Dual::new(s, c * self.eps), Dual::new(c, -s * self.eps))
    }
}

/// Number of samples a [`Lanes4`] carries.
pub(crate) const LANES: usize = 4;

/// Four independent `f64` samples (lanes) moved through a pass together: every operation is applied
/// lane by lane with exactly the `f64` operation, so lane `k` of a [`Real`]-generic computation is
/// bitwise the `f64` computation of sample `k`. The element-wise array operations let LLVM use SIMD
/// registers (two lanes per SSE2 instruction on baseline x86-64).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Lanes4(pub [f64; LANES]);

impl Lanes4 {
    /// `f` applied lane by lane to `self` and `o` (spelt out: `array::map` may stay a call).
    #[inline(always)]
    fn zip(self, o: Lanes4, f: impl Fn(f64, f64) -> f64) -> Lanes4 {
        let (a, b) = (self.0, o.0);
        Lanes4([f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])])
    }
    /// `f` applied lane by lane.
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Lanes4 {
        let a = self.0;
        Lanes4([f(a[0]), f(a[1]), f(a[2]), f(a[3])])
    }
    /// `f` applied lane by lane, for a function of two results.
    #[inline(always)]
    fn map2(self, f: impl Fn(f64) -> (f64, f64)) -> (Lanes4, Lanes4) {
        let a = self.0;
        let (r0, r1, r2, r3) = (f(a[0]), f(a[1]), f(a[2]), f(a[3]));
        (
            Lanes4([r0.0, r1.0, r2.0, r3.0]),
            Lanes4([r0.1, r1.1, r2.1, r3.1]),
        )
    }
}

impl Add for Lanes4 {
    type Output = Lanes4;
    #[inline(always)]
    fn add(self, o: Lanes4) -> Lanes4 {
        self.zip(o, |x, y| x + y)
    }
}

impl Sub for Lanes4 {
    type Output = Lanes4;
    #[inline(always)]
    fn sub(self, o: Lanes4) -> Lanes4 {
        self.zip(o, |x, y| x - y)
    }
}

impl Mul for Lanes4 {
    type Output = Lanes4;
    #[inline(always)]
    fn mul(self, o: Lanes4) -> Lanes4 {
        self.zip(o, |x, y| x * y)
    }
}

impl Mul<f64> for Lanes4 {
    type Output = Lanes4;
    #[inline(always)]
    fn mul(self, k: f64) -> Lanes4 {
        self.map(|x| x * k)
    }
}

impl Neg for Lanes4 {
    type Output = Lanes4;
    #[inline(always)]
    fn neg(self) -> Lanes4 {
        self.map(|x| -x)
    }
}

impl AddAssign for Lanes4 {
    #[inline(always)]
    fn add_assign(&mut self, o: Lanes4) {
        *self = *self + o;
    }
}

impl SubAssign for Lanes4 {
    #[inline(always)]
    fn sub_assign(&mut self, o: Lanes4) {
        *self = *self - o;
    }
}

impl Real for Lanes4 {
    #[inline(always)]
    fn constant(value: f64) -> Self {
        Lanes4([value; LANES])
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        self.map2(f64::sin_cos)
    }
    /// Lane 0 (the lanes are independent samples; none is "the" value).
    #[inline(always)]
    fn value(self) -> f64 {
        self.0[0]
    }
    /// [`sin_cos_poly`] of each lane; when every lane is in the branch-free range, as one
    /// straight-line (vectorisable) evaluation.
    #[inline(always)]
    fn sin_cos_poly(self) -> (Self, Self) {
        if self.0.iter().all(|x| x.abs() <= SIN_COS_POLY_MAX) {
            self.map2(sin_cos_reduced)
        } else {
            self.map2(sin_cos_poly)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_poly_is_within_two_ulp_of_libm_and_on_the_unit_circle() {
        let ulp = f64::EPSILON;
        let mut worst: f64 = 0.0;
        // dense over the joint range, plus multiples of π/4 (quadrant edges) and large angles
        let grid = (-200_000..=200_000).map(|i| f64::from(i) * 5e-5);
        let edges = (-400..=400).flat_map(|k| {
            let x = f64::from(k) * std::f64::consts::FRAC_PI_4;
            [x, x.next_up(), x.next_down()]
        });
        let large = [
            1e3,
            -2.5e4,
            99_999.0,
            1.0e5,
            1.0e5_f64.next_up(),
            3e7,
            -1e12,
        ];
        for x in grid.chain(edges).chain(large) {
            let (s, c) = sin_cos_poly(x);
            let (ls, lc) = x.sin_cos();
            // error relative to the larger of the pair's magnitudes (both are ≤ 1)
            worst = worst.max((s - ls).abs()).max((c - lc).abs());
            assert!(
                (s - ls).abs() <= 2.0 * ulp && (c - lc).abs() <= 2.0 * ulp,
                "x = {x}: ({s}, {c}) vs libm ({ls}, {lc})"
            );
            assert!((s * s + c * c - 1.0).abs() <= 4.0 * ulp, "x = {x}");
        }
        assert!(worst > 0.0, "the kernel is not libm itself");
        assert_eq!(sin_cos_poly(0.0), (0.0, 1.0));
        assert!(sin_cos_poly(f64::NAN).0.is_nan());
    }

    #[test]
    fn lanes_give_the_bits_of_each_scalar() {
        let xs = [0.3, -2.9, 1e6, 7.0];
        let lanes = Lanes4(xs);
        let (s, c) = lanes.sin_cos_poly();
        let (ls, lc) = lanes.sin_cos();
        for (k, &x) in xs.iter().enumerate() {
            let (es, ec) = sin_cos_poly(x);
            assert_eq!(
                (s.0[k].to_bits(), c.0[k].to_bits()),
                (es.to_bits(), ec.to_bits())
            );
            let (es, ec) = x.sin_cos();
            assert_eq!(
                (ls.0[k].to_bits(), lc.0[k].to_bits()),
                (es.to_bits(), ec.to_bits())
            );
        }
        let (a, b) = (
            Lanes4([1.5, -0.25, 3.0, 1e-300]),
            Lanes4([2.0, 4.0, -0.5, 1e300]),
        );
        for k in 0..LANES {
            let (x, y) = (a.0[k], b.0[k]);
            assert_eq!((a * b).0[k], x * y);
            assert_eq!((a + b).0[k], x + y);
            assert_eq!((a - b).0[k], x - y);
            assert_eq!((-a).0[k], -x);
            assert_eq!((a * 3.5).0[k], x * 3.5);
        }
        let (mut p, mut m) = (a, a);
        p += b;
        m -= b;
        assert_eq!((p, m), (a + b, a - b));
    }

    #[test]
    fn dual_product_and_trig_follow_the_chain_rule() {
        // f(x) = x² sin x, f′(x) = 2x sin x + x² cos x
        let x = 0.7_f64;
        let d = Dual::new(x, 1.0);
        let (s, _) = d.sin_cos();
        let f = d * d * s;
        assert!((f.re - x * x * x.sin()).abs() < 1e-15);
        assert!((f.eps - (2.0 * x * x.sin() + x * x * x.cos())).abs() < 1e-15);
        let (_, c) = (d * 3.0).sin_cos();
        assert!((c.eps + 3.0 * (3.0 * x).sin()).abs() < 1e-15);
    }
}
