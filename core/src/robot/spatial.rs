//! Small fixed-size 3-D algebra generic over [`Real`], and the 6-D spatial motion/force pair
//! operations the recursive algorithms use (Featherstone, *Rigid Body Dynamics Algorithms*, ch. 2).
//!
//! Spatial motion vectors are `(ω, v)`: angular velocity and the linear velocity of the body point at
//! the frame origin; spatial forces are `(n, f)`: moment about the frame origin and force. A rigid
//! transform from frame `p` to frame `c` is given by `rot` (c's axes in p coordinates, i.e. the
//! rotation `ᵖR_c`) and `trans` (c's origin in p coordinates).

use super::dual::Real;
use std::ops::{Add, AddAssign, Mul, Neg, Sub};

/// A 3-vector.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct V3<T> {
    /// x component.
    pub x: T,
    /// y component.
    pub y: T,
    /// z component.
    pub z: T,
}

impl<T: Real> V3<T> {
    /// `(x, y, z)`.
    #[inline(always)]
    pub fn new(x: T, y: T, z: T) -> Self {
        Self { x, y, z }
    }
    /// The zero vector.
    #[inline(always)]
    pub fn zero() -> Self {
        Self::default()
    }
    /// Lifts an `f64` vector to constants of `T`.
    #[inline(always)]
    pub fn lift(v: V3<f64>) -> Self {
        Self::new(T::constant(v.x), T::constant(v.y), T::constant(v.z))
    }
    /// Dot product.
    #[inline(always)]
    pub fn dot(self, o: Self) -> T {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    /// Dot product with an `f64` vector.
    #[inline(always)]
    pub fn dot_f(self, o: V3<f64>) -> T {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    /// Cross product `self × o`.
    #[inline(always)]
    pub fn cross(self, o: Self) -> Self {
        Self::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }
    /// Cross product `self × o` with an `f64` right factor.
    #[inline(always)]
    pub fn cross_f(self, o: V3<f64>) -> Self {
        Self::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }
    /// `s · self` for a scalar `s`.
    #[inline(always)]
    pub fn scale(self, s: T) -> Self {
        Self::new(self.x * s, self.y * s, self.z * s)
    }
    /// `[x, y, z]`.
    #[inline(always)]
    pub(crate) fn to_array(self) -> [T; 3] {
        [self.x, self.y, self.z]
    }
    /// From `[x, y, z]`.
    #[inline(always)]
    pub(crate) fn from_array(a: [T; 3]) -> Self {
        Self::new(a[0], a[1], a[2])
    }
}

impl V3<f64> {
    /// Converts to nalgebra.
    pub fn to_na(self) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::new(self.x, self.y, self.z)
    }
    /// Converts from nalgebra.
    pub fn from_na(v: &nalgebra::Vector3<f64>) -> Self {
        Self::new(v.x, v.y, v.z)
    }
    /// Euclidean norm.
    pub fn norm(self) -> f64 {
        self.dot(self).sqrt()
    }
    /// `f · self` where `f` is a `T`: lifts to `T`.
    #[inline(always)]
    pub fn times<T: Real>(self, s: T) -> V3<T> {
        V3::new(s * self.x, s * self.y, s * self.z)
    }
}

impl<T: Real> Add for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}

impl<T: Real> Sub for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}

impl<T: Real> Neg for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self::new(-self.x, -self.y, -self.z)
    }
}

impl<T: Real> AddAssign for V3<T> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        self.x += o.x;
        self.y += o.y;
        self.z += o.z;
    }
}

impl<T: Real> Mul<f64> for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, k: f64) -> Self {
        Self::new(self.x * k, self.y * k, self.z * k)
    }
}

/// A 3×3 matrix, row-major: `m[r][c]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct M3<T> {
    /// Rows.
    pub m: [[T; 3]; 3],
}

impl<T: Real> M3<T> {
    /// The identity.
    #[inline(always)]
    pub fn identity() -> Self {
        let o = T::constant(1.0);
        let z = T::constant(0.0);
        Self {
            m: [[o, z, z], [z, o, z], [z, z, o]],
        }
    }
    /// Lifts an `f64` matrix to constants of `T`.
    #[inline(always)]
    pub fn lift(a: &M3<f64>) -> Self {
        let mut m = [[T::constant(0.0); 3]; 3];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, e) in row.iter_mut().enumerate() {
                *e = T::constant(a.m[r][c]);
            }
        }
        Self { m }
    }
    /// `self · v`.
    #[inline(always)]
    pub fn mul_vec(&self, v: V3<T>) -> V3<T> {
        let m = &self.m;
        V3::new(
            m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
            m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
        )
    }
    /// `selfᵀ · v`.
    #[inline(always)]
    pub fn tr_mul_vec(&self, v: V3<T>) -> V3<T> {
        let m = &self.m;
        V3::new(
            m[0][0] * v.x + m[1][0] * v.y + m[2][0] * v.z,
            m[0][1] * v.x + m[1][1] * v.y + m[2][1] * v.z,
            m[0][2] * v.x + m[1][2] * v.y + m[2][2] * v.z,
        )
    }
    /// `self · v` for an `f64` vector.
    #[inline(always)]
    pub fn mul_vec_f(&self, v: V3<f64>) -> V3<T> {
        let m = &self.m;
        V3::new(
            m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
            m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
        )
    }
    /// Rotation by `angle` (a `T`) about the unit axis `a` (Rodrigues: `cI + s[a]× + (1−c)aaᵀ`).
    #[inline(always)]
    pub fn axis_angle(a: V3<f64>, angle: T) -> Self {
        let (s, c) = angle.sin_cos();
        let t = T::constant(1.0) - c;
        let (x, y, z) = (a.x, a.y, a.z);
        Self {
            m: [
                [c + t * (x * x), t * (x * y) - s * z, t * (x * z) + s * y],
                [t * (x * y) + s * z, c + t * (y * y), t * (y * z) - s * x],
                [t * (x * z) - s * y, t * (y * z) + s * x, c + t * (z * z)],
            ],
        }
    }
}

impl M3<f64> {
    /// Product `self · o` with a `T` right factor.
    #[inline(always)]
    pub fn mul_mat<T: Real>(&self, o: &M3<T>) -> M3<T> {
        let a = &self.m;
        let b = &o.m;
        let mut m = [[T::constant(0.0); 3]; 3];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, e) in row.iter_mut().enumerate() {
                *e = b[0][c] * a[r][0] + b[1][c] * a[r][1] + b[2][c] * a[r][2];
            }
        }
        M3 { m }
    }
    /// Transpose.
    pub fn transpose(&self) -> Self {
        let a = &self.m;
        Self {
            m: [
                [a[0][0], a[1][0], a[2][0]],
                [a[0][1], a[1][1], a[2][1]],
                [a[0][2], a[1][2], a[2][2]],
            ],
        }
    }
    /// Fixed-axis roll–pitch–yaw rotation as URDF defines it: `Rz(yaw)·Ry(pitch)·Rx(roll)`.
    pub fn from_rpy(roll: f64, pitch: f64, yaw: f64) -> Self {
        let (sr, cr) = roll.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let (sy, cy) = yaw.sin_cos();
        Self {
            m: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
        }
    }
    /// Converts to nalgebra.
    pub fn to_na(&self) -> nalgebra::Matrix3<f64> {
        let a = &self.m;
        nalgebra::Matrix3::new(
            a[0][0], a[0][1], a[0][2], a[1][0], a[1][1], a[1][2], a[2][0], a[2][1], a[2][2],
        )
    }
    /// Elementwise sum.
    pub fn plus(&self, o: &Self) -> Self {
        let mut m = self.m;
        for (r, row) in m.iter_mut().enumerate() {
            for (c, e) in row.iter_mut().enumerate() {
                *e += o.m[r][c];
            }
        }
        Self { m }
    }
    /// `R · self · Rᵀ`.
    pub fn rotated(&self, r: &Self) -> Self {
        r.mul_mat(self).mul_mat(&r.transpose())
    }
    /// `m(|c|²·1 − c·cᵀ)`: the inertia of a point mass `m` at `c` about the origin.
    pub fn point_inertia(mass: f64, c: V3<f64>) -> Self {
        let cc = c.dot(c);
        let v = [c.x, c.y, c.z];
        let mut m = [[0.0; 3]; 3];
        for (r, row) in m.iter_mut().enumerate() {
            for (k, e) in row.iter_mut().enumerate() {
                let d = if r == k { cc } else { 0.0 };
                *e = mass * (d - v[r] * v[k]);
            }
        }
        Self { m }
    }
    /// Whether all entries are finite.
    pub fn is_finite(&self) -> bool {
        self.m.iter().flatten().all(|x| x.is_finite())
    }
}

/// A rotation by angle θ about coordinate axis `K` (0 = x, 1 = y, 2 = z), held as `(sin θ, cos θ)`: the
/// joint rotation of a revolute joint whose frame is aligned with its parent's and whose axis is
/// `±e_K` (`sin` carries the axis sign). Applying it touches only the two coordinates it mixes, where
/// a full 3×3 product would spend five of nine products on exact zeros and ones.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct AxisTurn<T, const K: usize> {
    /// sin θ.
    pub sin: T,
    /// cos θ.
    pub cos: T,
}

impl<T: Real, const K: usize> AxisTurn<T, K> {
    /// The coordinates the rotation mixes, in the order that makes it `+θ` about `e_K`.
    pub(crate) const PLANE: (usize, usize) = ((K + 1) % 3, (K + 2) % 3);

    /// `R · v`.
    #[inline(always)]
    pub fn mul_vec(&self, v: V3<T>) -> V3<T> {
        let (i, j) = Self::PLANE;
        let a = v.to_array();
        let mut r = a;
        r[i] = self.cos * a[i] - self.sin * a[j];
        r[j] = self.sin * a[i] + self.cos * a[j];
        V3::from_array(r)
    }
    /// `Rᵀ · v`.
    #[inline(always)]
    pub fn tr_mul_vec(&self, v: V3<T>) -> V3<T> {
        let (i, j) = Self::PLANE;
        let a = v.to_array();
        let mut r = a;
        r[i] = self.cos * a[i] + self.sin * a[j];
        r[j] = self.cos * a[j] - self.sin * a[i];
        V3::from_array(r)
    }
    /// `v × (w · e_K)`: the cross product with a vector along the axis, computed on its two
    /// non-zero coordinates (the `K` coordinate of the result is zero).
    #[inline(always)]
    pub fn cross_axis(v: V3<T>, w: T) -> (T, T) {
        let (i, j) = Self::PLANE;
        let a = v.to_array();
        (a[j] * w, -(a[i] * w))
    }
    /// Motion transform parent → child for this rotation and a translation `trans` of the child
    /// origin (`None`: the origins coincide); as [`Motion::to_child`].
    #[inline(always)]
    pub fn motion_to_child(&self, m: &Motion<T>, trans: Option<V3<T>>) -> Motion<T> {
        let lin = match trans {
            Some(t) => m.lin - t.cross(m.ang),
            None => m.lin,
        };
        Motion {
            ang: self.tr_mul_vec(m.ang),
            lin: self.tr_mul_vec(lin),
        }
    }
    /// Force transform child → parent; as [`Force::to_parent`].
    #[inline(always)]
    pub fn force_to_parent(&self, f: &Force<T>, trans: Option<V3<T>>) -> Force<T> {
        let lin = self.mul_vec(f.lin);
        let ang = self.mul_vec(f.ang);
        Force {
            ang: match trans {
                Some(t) => ang + t.cross(lin),
                None => ang,
            },
            lin,
        }
    }
}

/// A spatial motion vector `(ω, v)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion<T> {
    /// Angular part ω.
    pub ang: V3<T>,
    /// Linear part v (velocity of the body point at the frame origin).
    pub lin: V3<T>,
}

/// A spatial force vector `(n, f)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Force<T> {
    /// Moment about the frame origin.
    pub ang: V3<T>,
    /// Force.
    pub lin: V3<T>,
}

/// `+`, `−`, negation and scaling by an `f64`, part by part, for a spatial vector type.
macro_rules! spatial_ops {
    ($t:ident) => {
        impl<T: Real> Add for $t<T> {
            type Output = Self;
            #[inline(always)]
            fn add(self, o: Self) -> Self {
                $t {
                    ang: self.ang + o.ang,
                    lin: self.lin + o.lin,
                }
            }
        }

        impl<T: Real> Sub for $t<T> {
            type Output = Self;
            #[inline(always)]
            fn sub(self, o: Self) -> Self {
                $t {
                    ang: self.ang - o.ang,
                    lin: self.lin - o.lin,
                }
            }
        }

        impl<T: Real> Neg for $t<T> {
            type Output = Self;
            #[inline(always)]
            fn neg(self) -> Self {
                $t {
                    ang: -self.ang,
                    lin: -self.lin,
                }
            }
        }

        impl<T: Real> Mul<f64> for $t<T> {
            type Output = Self;
            #[inline(always)]
            fn mul(self, k: f64) -> Self {
                $t {
                    ang: self.ang * k,
                    lin: self.lin * k,
                }
            }
        }
    };
}

spatial_ops!(Motion);
spatial_ops!(Force);

impl<T: Real> Motion<T> {
    /// Motion cross product `self ×ₘ m = (ω×ω₂, ω×v₂ + v×ω₂)`.
    #[inline(always)]
    pub fn cross_motion(&self, m: &Motion<T>) -> Motion<T> {
        Motion {
            ang: self.ang.cross(m.ang),
            lin: self.ang.cross(m.lin) + self.lin.cross(m.ang),
        }
    }
    /// Force cross product `self ×* f = (ω×n + v×f, ω×f)`.
    #[inline(always)]
    pub fn cross_force(&self, f: &Force<T>) -> Force<T> {
        Force {
            ang: self.ang.cross(f.ang) + self.lin.cross(f.lin),
            lin: self.ang.cross(f.lin),
        }
    }
    /// Transforms a motion from the parent frame to the child frame of `(rot, trans)`:
    /// `ω_c = Rᵀω_p`, `v_c = Rᵀ(v_p − r×ω_p)`.
    #[inline(always)]
    pub fn to_child(&self, rot: &M3<T>, trans: V3<T>) -> Motion<T> {
        Motion {
            ang: rot.tr_mul_vec(self.ang),
            lin: rot.tr_mul_vec(self.lin - trans.cross(self.ang)),
        }
    }
    /// Dot product with a force (power).
    #[inline(always)]
    pub fn dot(&self, f: &Force<T>) -> T {
        self.ang.dot(f.ang) + self.lin.dot(f.lin)
    }
}

impl<T: Real> Force<T> {
    /// Transforms a force from the child frame of `(rot, trans)` to the parent frame:
    /// `f_p = R f_c`, `n_p = R n_c + r × f_p`.
    #[inline(always)]
    pub fn to_parent(&self, rot: &M3<T>, trans: V3<T>) -> Force<T> {
        let lin = rot.mul_vec(self.lin);
        Force {
            ang: rot.mul_vec(self.ang) + trans.cross(lin),
            lin,
        }
    }
}

/// Rigid-body inertia about the body frame origin: mass `m`, first moment `h = m·c` and rotational
/// inertia `I_o` about the origin, all in body coordinates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Inertia {
    /// Mass (kg).
    pub mass: f64,
    /// First moment of mass `m·c` (kg·m).
    pub first_moment: V3<f64>,
    /// Rotational inertia about the frame origin (kg·m²).
    pub rotational: M3<f64>,
}

impl Inertia {
    /// Spatial momentum-like product `I·m = (I_o ω + h×v, m v − h×ω)`.
    #[inline(always)]
    pub fn apply<T: Real>(&self, m: &Motion<T>) -> Force<T> {
        let h = V3::<T>::lift(self.first_moment);
        let io = &self.rotational.m;
        let w = m.ang;
        let iw = V3::new(
            w.x * io[0][0] + w.y * io[0][1] + w.z * io[0][2],
            w.x * io[1][0] + w.y * io[1][1] + w.z * io[1][2],
            w.x * io[2][0] + w.y * io[2][1] + w.z * io[2][2],
        );
        Force {
            ang: iw + h.cross(m.lin),
            lin: m.lin * self.mass - h.cross(w),
        }
    }
    /// The sum of two inertias expressed in the same frame.
    pub fn plus(&self, o: &Inertia) -> Inertia {
        Inertia {
            mass: self.mass + o.mass,
            first_moment: self.first_moment + o.first_moment,
            rotational: self.rotational.plus(&o.rotational),
        }
    }
    /// This inertia (given in a child frame) expressed in the parent frame of `(rot, trans)`.
    pub fn to_parent(&self, rot: &M3<f64>, trans: V3<f64>) -> Inertia {
        let h = rot.mul_vec(self.first_moment);
        let r = trans;
        let mut i = self.rotational.rotated(rot);
        // Σ m |x+r|²1 − (x+r)(x+r)ᵀ expands into the rotated term, cross terms in h, and m(|r|²1 − rrᵀ)
        let hr = h.dot(r);
        let hv = [h.x, h.y, h.z];
        let rv = [r.x, r.y, r.z];
        let shift = M3::point_inertia(self.mass, r);
        for a in 0..3 {
            for b in 0..3 {
                let d = if a == b { 2.0 * hr } else { 0.0 };
                i.m[a][b] += d - hv[a] * rv[b] - rv[a] * hv[b] + shift.m[a][b];
            }
        }
        Inertia {
            mass: self.mass,
            first_moment: h + r * self.mass,
            rotational: i,
        }
    }
}
