//! Direct least-squares ellipse fitting: Fitzgibbon, Pilu & Fisher (1999), "Direct least
//! square fitting of ellipses", in the numerically stable form of Halíř & Flusser (1998),
//! "Numerically stable direct least squares fitting of ellipses". The points are first
//! centred and scaled to unit spread (Hartley-style normalisation), which keeps the
//! scatter matrices well conditioned for pixel coordinates in the hundreds.

use nalgebra::{Matrix3, Vector3};

/// An ellipse: centre, semi-axes (`semi_major >= semi_minor`) and the angle of the major
/// axis from the x axis, in `(-π/2, π/2]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    pub centre: [f64; 2],
    pub semi_major: f64,
    pub semi_minor: f64,
    pub angle_rad: f64,
}

impl Ellipse {
    /// Half the extent of the ellipse along x (its horizontal half-width).
    #[must_use]
    pub fn half_width_x(&self) -> f64 {
        let (s, c) = self.angle_rad.sin_cos();
        (self.semi_major * self.semi_major * c * c + self.semi_minor * self.semi_minor * s * s)
            .sqrt()
    }

    /// The point at parameter `t` on the outline.
    #[must_use]
    pub fn point(&self, t: f64) -> [f64; 2] {
        let (s, c) = self.angle_rad.sin_cos();
        let (x, y) = (self.semi_major * t.cos(), self.semi_minor * t.sin());
        [
            self.centre[0] + c * x - s * y,
            self.centre[1] + s * x + c * y,
        ]
    }
}

/// Why no ellipse could be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("need at least 6 points, got {0}")]
    TooFewPoints(usize),
    #[error("points are not finite")]
    NotFinite,
    #[error("points are degenerate (collinear or coincident)")]
    Degenerate,
    #[error("the best conic through the points is not an ellipse")]
    NotAnEllipse,
}

/// Fits an ellipse to points on (or near) its outline.
///
/// # Errors
/// Fewer than 6 points, non-finite or degenerate points, or no elliptical solution.
pub fn fit_ellipse(points: &[[f64; 2]]) -> Result<Ellipse, FitError> {
    let n = points.len();
    if n < 6 {
        return Err(FitError::TooFewPoints(n));
    }
    if points.iter().flatten().any(|v| !v.is_finite()) {
        return Err(FitError::NotFinite);
    }
    // Normalise: centre on the mean, scale so the RMS distance is sqrt(2).
    let mean = points
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]])
        .map(|s| s / n as f64);
    let rms = (points
        .iter()
        .map(|p| (p[0] - mean[0]).powi(2) + (p[1] - mean[1]).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    if rms < 1e-12 {
        return Err(FitError::Degenerate);
    }
    let scale = std::f64::consts::SQRT_2 / rms;
    // Scatter matrices S1 = D1ᵀD1, S2 = D1ᵀD2, S3 = D2ᵀD2 with D1 = [x² xy y²], D2 = [x y 1].
    let (mut s1, mut s2, mut s3) = (Matrix3::zeros(), Matrix3::zeros(), Matrix3::zeros());
    for p in points {
        let (x, y) = ((p[0] - mean[0]) * scale, (p[1] - mean[1]) * scale);
        let d1 = Vector3::new(x * x, x * y, y * y);
        let d2 = Vector3::new(x, y, 1.0);
        s1 += d1 * d1.transpose();
        s2 += d1 * d2.transpose();
        s3 += d2 * d2.transpose();
    }
    // Collinear points make S3 (near) singular: reject on its relative determinant.
    let s3_scale = (s3.trace() / 3.0).powi(3);
    let det = s3.determinant().abs();
    if det.is_nan() || det <= 1e-10 * s3_scale {
        return Err(FitError::Degenerate);
    }
    let s3_inv = s3.try_inverse().ok_or(FitError::Degenerate)?;
    let t = -s3_inv * s2.transpose();
    let m = s1 + s2 * t;
    // Premultiply by the inverse of the constraint matrix C1 = [[0,0,2],[0,-1,0],[2,0,0]].
    let m = Matrix3::from_rows(&[
        (m.row(2) / 2.0).into_owned(),
        (-m.row(1)).into_owned(),
        (m.row(0) / 2.0).into_owned(),
    ]);
    let a1 = elliptical_eigenvector(&m).ok_or(FitError::NotAnEllipse)?;
    let a2 = t * a1;
    let conic = [a1[0], a1[1], a1[2], a2[0], a2[1], a2[2]];
    let e = conic_to_ellipse(conic).ok_or(FitError::NotAnEllipse)?;
    Ok(Ellipse {
        centre: [e.centre[0] / scale + mean[0], e.centre[1] / scale + mean[1]],
        semi_major: e.semi_major / scale,
        semi_minor: e.semi_minor / scale,
        angle_rad: e.angle_rad,
    })
}

/// The eigenvector `a` of `m` with `4 a0 a2 - a1² > 0` (the ellipse constraint).
fn elliptical_eigenvector(m: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let schur = nalgebra::linalg::Schur::try_new(*m, 1e-14, 200)?;
    let lambdas = schur.complex_eigenvalues();
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for l in lambdas.iter() {
        if l.im.abs() > 1e-9 * (1.0 + l.re.abs()) {
            continue;
        }
        let a = m - Matrix3::identity() * l.re;
        // The eigenvector spans the null space of (M - λI): the largest cross product of
        // two of its rows.
        let rows = [
            a.row(0).transpose(),
            a.row(1).transpose(),
            a.row(2).transpose(),
        ];
        let v = [
            rows[0].cross(&rows[1]),
            rows[0].cross(&rows[2]),
            rows[1].cross(&rows[2]),
        ]
        .into_iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
        let norm = v.norm();
        if norm < 1e-300 {
            continue;
        }
        let v = v / norm;
        let cond = 4.0 * v[0] * v[2] - v[1] * v[1];
        if cond > 0.0 && best.as_ref().is_none_or(|(c, _)| cond > *c) {
            best = Some((cond, v));
        }
    }
    best.map(|(_, v)| v)
}

/// Geometric parameters of the conic `A x² + B xy + C y² + D x + E y + F = 0`.
fn conic_to_ellipse([a, b, c, d, e, f]: [f64; 6]) -> Option<Ellipse> {
    let den = b * b - 4.0 * a * c;
    if den >= 0.0 {
        return None;
    }
    let x0 = (2.0 * c * d - b * e) / den;
    let y0 = (2.0 * a * e - b * d) / den;
    let q = ((a - c).powi(2) + b * b).sqrt();
    let k = 2.0 * (a * e * e + c * d * d - b * d * e + den * f);
    let major2 = k * ((a + c) + q);
    let minor2 = k * ((a + c) - q);
    if !(major2 > 0.0 && minor2 > 0.0) {
        return None;
    }
    let semi_major = -major2.sqrt() / den;
    let semi_minor = -minor2.sqrt() / den;
    let angle = if b != 0.0 {
        ((c - a - q) / b).atan()
    } else if a < c {
        0.0
    } else {
        std::f64::consts::FRAC_PI_2
    };
    let angle = if angle <= -std::f64::consts::FRAC_PI_2 {
        angle + std::f64::consts::PI
    } else {
        angle
    };
    (semi_major.is_finite() && semi_minor.is_finite()).then_some(Ellipse {
        centre: [x0, y0],
        semi_major: semi_major.max(semi_minor),
        semi_minor: semi_minor.min(semi_major),
        angle_rad: angle,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn angle_diff(a: f64, b: f64) -> f64 {
        // Axis angles are defined modulo π.
        let d = (a - b).rem_euclid(std::f64::consts::PI);
        d.min(std::f64::consts::PI - d)
    }

    #[test]
    fn recovers_exact_ellipses_at_many_angles() {
        for k in 0..12 {
            let truth = Ellipse {
                centre: [320.0 + k as f64, 240.0 - 2.0 * k as f64],
                semi_major: 40.0 + k as f64,
                semi_minor: 15.0,
                angle_rad: -1.5 + 0.27 * k as f64,
            };
            let pts: Vec<_> = (0..30).map(|i| truth.point(i as f64 * 0.21)).collect();
            let e = fit_ellipse(&pts).unwrap();
            assert!((e.centre[0] - truth.centre[0]).abs() < 1e-6, "{k}: {e:?}");
            assert!((e.centre[1] - truth.centre[1]).abs() < 1e-6, "{k}: {e:?}");
            assert!((e.semi_major - truth.semi_major).abs() < 1e-6, "{k}: {e:?}");
            assert!((e.semi_minor - truth.semi_minor).abs() < 1e-6, "{k}: {e:?}");
            assert!(
                angle_diff(e.angle_rad, truth.angle_rad) < 1e-6,
                "{k}: {e:?}"
            );
        }
    }

    #[test]
    fn recovers_a_known_ellipse_under_pixel_noise() {
        let truth = Ellipse {
            centre: [412.0, 188.0],
            semi_major: 60.0,
            semi_minor: 25.0,
            angle_rad: 0.4,
        };
        let noise = Normal::new(0.0, 0.5).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut worst = [0.0f64; 4];
        for _ in 0..50 {
            let pts: Vec<_> = (0..48)
                .map(|i| {
                    let p = truth.point(i as f64 * std::f64::consts::TAU / 48.0);
                    [p[0] + noise.sample(&mut rng), p[1] + noise.sample(&mut rng)]
                })
                .collect();
            let e = fit_ellipse(&pts).unwrap();
            let err = [
                (e.centre[0] - truth.centre[0]).hypot(e.centre[1] - truth.centre[1]),
                (e.semi_major - truth.semi_major).abs(),
                (e.semi_minor - truth.semi_minor).abs(),
                angle_diff(e.angle_rad, truth.angle_rad),
            ];
            for (w, x) in worst.iter_mut().zip(err) {
                *w = w.max(x);
            }
        }
        assert!(
            worst[0] < 0.8 && worst[1] < 0.6 && worst[2] < 0.6 && worst[3] < 0.02,
            "{worst:?}"
        );
    }

    #[test]
    fn a_partial_arc_still_fits_and_bad_input_is_an_error() {
        let truth = Ellipse {
            centre: [0.0, 0.0],
            semi_major: 3.0,
            semi_minor: 2.0,
            angle_rad: 0.0,
        };
        let arc: Vec<_> = (0..20).map(|i| truth.point(i as f64 * 0.1)).collect();
        let e = fit_ellipse(&arc).unwrap();
        assert!((e.semi_major - 3.0).abs() < 1e-6 && (e.semi_minor - 2.0).abs() < 1e-6);
        assert_eq!(fit_ellipse(&arc[..5]), Err(FitError::TooFewPoints(5)));
        let line: Vec<_> = (0..10).map(|i| [i as f64, 2.0 * i as f64]).collect();
        assert!(fit_ellipse(&line).is_err());
        let mut nan = arc.clone();
        nan[3][0] = f64::NAN;
        assert_eq!(fit_ellipse(&nan), Err(FitError::NotFinite));
    }
}
