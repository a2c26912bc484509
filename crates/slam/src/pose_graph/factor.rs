//! The SE(2) relative-pose factor: residual and analytic Jacobians.
//!
//! A constraint says "pose `to` seen from pose `from` is `from_from_to`". With the
//! estimates `world_from_a`, `world_from_b` the residual is (g2o / cartographer form)
//! `e_t = R_zᵀ (R_aᵀ (t_b − t_a) − t_z)`, `e_θ = wrap(θ_b − θ_a − θ_z)`.

use crate::pose::{Pose2, normalize_angle};

/// 3-vector `[x, y, θ]`.
pub type Vec3 = [f64; 3];
/// Row-major 3x3 matrix.
pub type Mat3 = [[f64; 3]; 3];

/// Residual of a relative-pose measurement and its Jacobians with respect to
/// `(x, y, θ)` of `world_from_a` and `world_from_b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearized {
    pub residual: Vec3,
    pub jacobian_a: Mat3,
    pub jacobian_b: Mat3,
}

/// Residual only (cheap, for cost evaluation).
#[must_use]
pub fn residual(world_from_a: &Pose2, world_from_b: &Pose2, a_from_b_measured: &Pose2) -> Vec3 {
    let (sa, ca) = world_from_a.theta_rad.sin_cos();
    let (sz, cz) = a_from_b_measured.theta_rad.sin_cos();
    let dx = world_from_b.x_m - world_from_a.x_m;
    let dy = world_from_b.y_m - world_from_a.y_m;
    // R_aᵀ (t_b − t_a) − t_z
    let px = ca * dx + sa * dy - a_from_b_measured.x_m;
    let py = -sa * dx + ca * dy - a_from_b_measured.y_m;
    [
        cz * px + sz * py,
        -sz * px + cz * py,
        normalize_angle(
            world_from_b.theta_rad - world_from_a.theta_rad - a_from_b_measured.theta_rad,
        ),
    ]
}

/// Residual and Jacobians.
#[must_use]
pub fn linearize(
    world_from_a: &Pose2,
    world_from_b: &Pose2,
    a_from_b_measured: &Pose2,
) -> Linearized {
    let (sa, ca) = world_from_a.theta_rad.sin_cos();
    let (sz, cz) = a_from_b_measured.theta_rad.sin_cos();
    let dx = world_from_b.x_m - world_from_a.x_m;
    let dy = world_from_b.y_m - world_from_a.y_m;
    // A = R_zᵀ R_aᵀ = R(−(θ_a + θ_z)).
    let (s, c) = (world_from_a.theta_rad + a_from_b_measured.theta_rad).sin_cos();
    let a = [[c, s], [-s, c]];
    // d(R_aᵀ)/dθ_a · dt, then rotated by R_zᵀ.
    let ddx = -sa * dx + ca * dy;
    let ddy = -ca * dx - sa * dy;
    let dtheta = [cz * ddx + sz * ddy, -sz * ddx + cz * ddy];
    let jacobian_a = [
        [-a[0][0], -a[0][1], dtheta[0]],
        [-a[1][0], -a[1][1], dtheta[1]],
        [0.0, 0.0, -1.0],
    ];
    let jacobian_b = [
        [a[0][0], a[0][1], 0.0],
        [a[1][0], a[1][1], 0.0],
        [0.0, 0.0, 1.0],
    ];
    Linearized {
        residual: residual(world_from_a, world_from_b, a_from_b_measured),
        jacobian_a,
        jacobian_b,
    }
}

/// `eᵀ Ω e`.
#[must_use]
pub fn squared_mahalanobis(residual: &Vec3, information: &Mat3) -> f64 {
    let mut sum = 0.0;
    for (r, row) in information.iter().enumerate() {
        for (c, value) in row.iter().enumerate() {
            sum += residual[r] * value * residual[c];
        }
    }
    sum
}

/// `Aᵀ B C` for 3x3 matrices.
#[must_use]
pub fn at_b_c(a: &Mat3, b: &Mat3, c: &Mat3) -> Mat3 {
    let mut bc = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            bc[i][j] = (0..3).map(|k| b[i][k] * c[k][j]).sum();
        }
    }
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = (0..3).map(|k| a[k][i] * bc[k][j]).sum();
        }
    }
    out
}

/// `Aᵀ B v`.
#[must_use]
pub fn at_b_v(a: &Mat3, b: &Mat3, v: &Vec3) -> Vec3 {
    let bv: Vec3 = [0, 1, 2].map(|i| (0..3).map(|k| b[i][k] * v[k]).sum());
    [0, 1, 2].map(|i| (0..3).map(|k| a[k][i] * bv[k]).sum())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn residual_is_zero_at_the_measurement() {
        let a = Pose2::new(1.0, -2.0, 0.7);
        let z = Pose2::new(0.3, 0.4, -1.2);
        let b = a * z;
        let r = residual(&a, &b, &z);
        assert!(r.iter().all(|v| v.abs() < 1e-12), "{r:?}");
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let a = Pose2::new(1.0, -2.0, 0.7);
        let b = Pose2::new(2.5, 0.5, -2.1);
        let z = Pose2::new(0.9, 1.7, 3.0);
        let lin = linearize(&a, &b, &z);
        let h = 1e-7;
        for k in 0..3 {
            let bump = |p: &Pose2, sign: f64| {
                let mut q = *p;
                match k {
                    0 => q.x_m += sign * h,
                    1 => q.y_m += sign * h,
                    _ => q.theta_rad += sign * h,
                }
                q
            };
            let ra = residual(&bump(&a, 1.0), &b, &z);
            let rb = residual(&bump(&a, -1.0), &b, &z);
            let sa = residual(&a, &bump(&b, 1.0), &z);
            let sb = residual(&a, &bump(&b, -1.0), &z);
            for r in 0..3 {
                let da = normalize_angle(ra[r] - rb[r]) / (2.0 * h);
                let db = normalize_angle(sa[r] - sb[r]) / (2.0 * h);
                assert!(
                    (da - lin.jacobian_a[r][k]).abs() < 1e-6,
                    "A[{r}][{k}] {da} vs {}",
                    lin.jacobian_a[r][k]
                );
                assert!(
                    (db - lin.jacobian_b[r][k]).abs() < 1e-6,
                    "B[{r}][{k}] {db} vs {}",
                    lin.jacobian_b[r][k]
                );
            }
        }
    }
}
