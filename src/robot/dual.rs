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
    /// `f` applied lane by lane to `self` and `o`.
    #[inline(always)]
    fn zip(self, o: Lanes4, f: impl Fn(f64, f64) -> f64) -> Lanes4 {
        Lanes4(std::array::from_fn(|k| f(self.0[k], o.0[k])))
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
        Lanes4(self.0.map(|x| x * k))
    }
}

impl Neg for Lanes4 {
    type Output = Lanes4;
    #[inline(always)]
    fn neg(self) -> Lanes4 {
        Lanes4(self.0.map(|x| -x))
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
        let mut s = [0.0; LANES];
        let mut c = [0.0; LANES];
        for k in 0..LANES {
            (s[k], c[k]) = self.0[k].sin_cos();
        }
        (Lanes4(s), Lanes4(c))
    }
    /// Lane 0 (the lanes are independent samples; none is "the" value).
    #[inline(always)]
    fn value(self) -> f64 {
        self.0[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
