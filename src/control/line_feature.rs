//! Image line feature `(ρ, θ)` and point feature, with their interaction matrices.
//!
//! A line in normalised image coordinates is `x cos θ + y sin θ = ρ`. It is the image of a 3-D
//! line (point `P₀`, direction `u`, camera frame) and lies in the interpretation plane through
//! the optical centre with normal `n = P₀ × u`: `n·(x, y, 1) = 0`. Of the two representations
//! `(ρ, θ)` and `(−ρ, θ + π)` we keep the one with `sin θ ≥ 0`, so a horizontal line has
//! `θ = π/2` and the servo target "centred, horizontal" is `(0, π/2)`.
//!
//! With the camera velocity screw `(v, ω)` in the camera frame (a fixed point then moves as
//! `Ẋ = −v − ω × X`), and `aX + bY + cZ + d = 0` any plane that holds the 3-D line but not the
//! optical centre, the interaction matrix (Espiau, Chaumette, Rives 1992; paper 003, eq. 8–9) is
//!
//! ```text
//! λρ = (a ρ cosθ + b ρ sinθ + c)/d,   λθ = (a sinθ − b cosθ)/d
//! Lρ = [λρ cθ, λρ sθ, −λρ ρ,  (1+ρ²) sθ, −(1+ρ²) cθ,  0]
//! Lθ = [λθ cθ, λθ sθ, −λθ ρ,  −ρ cθ,     −ρ sθ,      −1]
//! ```
//!
//! checked against finite differences of the projected line in the tests.

use nalgebra::{Matrix2x6, Point3, Vector3};

use crate::{Error, Result};

/// A line of the image, in normalised coordinates, with `sin θ ≥ 0`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ImageLine {
    /// `ρ` of `x cos θ + y sin θ = ρ`: the signed distance of the line from the principal
    /// point (normalised units).
    pub rho: f64,
    /// Angle `θ` of the line's normal (rad), in [0, π] so that `sin θ ≥ 0`.
    pub theta_rad: f64,
}

/// A 3-D line in the camera frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraLine {
    /// A point on the line (camera frame, m).
    pub point: Point3<f64>,
    /// Direction of the line (camera frame).
    pub direction: Vector3<f64>,
}

impl CameraLine {
    /// Normal of the interpretation plane (through the optical centre and the line).
    fn interpretation_normal(&self) -> Vector3<f64> {
        self.point.coords.cross(&self.direction)
    }

    /// The image line; a 3-D line through the optical centre images to a point: error.
    pub fn image(&self) -> Result<ImageLine> {
        let u = self.direction.normalize();
        let n = self.point.coords.cross(&u);
        let nxy = (n.x * n.x + n.y * n.y).sqrt();
        if nxy.is_nan() || nxy <= 1e-12 * (1.0 + self.point.coords.norm()) {
            return Err(Error::Degenerate(
                "the 3-D line passes through the optical centre (or along the optical axis \
                 direction through it): its image is a point, not a line"
                    .into(),
            ));
        }
        let sign = if n.y < 0.0 { -1.0 } else { 1.0 };
        let (c, s) = (sign * n.x / nxy, sign * n.y / nxy);
        Ok(ImageLine {
            rho: -sign * n.z / nxy,
            theta_rad: s.atan2(c),
        })
    }

    /// A plane `aX + bY + cZ + d = 0` holding the line, perpendicular to the interpretation
    /// plane (so as far as possible from passing through the optical centre).
    pub fn second_plane(&self) -> Result<([f64; 3], f64)> {
        let u = self.direction.normalize();
        let n1 = self.interpretation_normal();
        let normal = u.cross(&n1);
        let norm = normal.norm();
        if norm < 1e-12 {
            return Err(Error::Degenerate(
                "the 3-D line passes through the optical centre".into(),
            ));
        }
        let normal = normal / norm;
        let d = -normal.dot(&self.point.coords);
        Ok(([normal.x, normal.y, normal.z], d))
    }

    /// Interaction matrix of the image line (2×6, rows ρ then θ).
    pub fn interaction(&self) -> Result<(ImageLine, Matrix2x6<f64>)> {
        let line = self.image()?;
        let ([a, b, c], d) = self.second_plane()?;
        let (ct, st) = (line.theta_rad.cos(), line.theta_rad.sin());
        let rho = line.rho;
        let l_rho = (a * rho * ct + b * rho * st + c) / d;
        let l_theta = (a * st - b * ct) / d;
        let m = Matrix2x6::new(
            l_rho * ct,
            l_rho * st,
            -l_rho * rho,
            (1.0 + rho * rho) * st,
            -(1.0 + rho * rho) * ct,
            0.0,
            l_theta * ct,
            l_theta * st,
            -l_theta * rho,
            -rho * ct,
            -rho * st,
            -1.0,
        );
        Ok((line, m))
    }
}

/// Error of a line to the "centred, horizontal" target `(0, π/2)`.
pub fn centred_horizontal_error(line: &ImageLine) -> [f64; 2] {
    [line.rho, line.theta_rad - std::f64::consts::FRAC_PI_2]
}

/// Interaction matrix of a normalised image point `(x, y)` at depth `Z` (2×6).
pub fn point_interaction(x: f64, y: f64, depth_m: f64) -> Matrix2x6<f64> {
    let iz = 1.0 / depth_m;
    Matrix2x6::new(
        -iz,
        0.0,
        x * iz,
        x * y,
        -(1.0 + x * x),
        y,
        0.0,
        -iz,
        y * iz,
        1.0 + y * y,
        -x * y,
        -x,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector6};

    /// Camera moved by the screw `(v, ω)·h` (camera frame): points are seen through the inverse.
    fn moved(screw: &Vector6<f64>, h: f64) -> Isometry3<f64> {
        let motion = Isometry3::from_parts(
            Translation3::new(screw[0] * h, screw[1] * h, screw[2] * h),
            UnitQuaternion::from_scaled_axis(Vector3::new(screw[3], screw[4], screw[5]) * h),
        );
        motion.inverse()
    }

    fn line_seen(line: &CameraLine, new_from_old: &Isometry3<f64>) -> ImageLine {
        CameraLine {
            point: new_from_old * line.point,
            direction: new_from_old * line.direction,
        }
        .image()
        .unwrap()
    }

    #[test]
    fn line_interaction_matches_finite_differences() {
        let lines = [
            CameraLine {
                point: Point3::new(0.1, -0.2, 1.0),
                direction: Vector3::new(1.0, 0.2, 0.3),
            },
            CameraLine {
                point: Point3::new(-0.3, 0.1, 0.8),
                direction: Vector3::new(0.2, 1.0, -0.4),
            },
            CameraLine {
                point: Point3::new(0.0, 0.05, 1.5),
                direction: Vector3::new(0.6, 0.01, 0.8),
            },
        ];
        let h = 1e-6;
        for line in &lines {
            let (_, m) = line.interaction().unwrap();
            for k in 0..6 {
                let mut screw = Vector6::zeros();
                screw[k] = 1.0;
                let plus = line_seen(line, &moved(&screw, h));
                let minus = line_seen(line, &moved(&screw, -h));
                let d_rho = (plus.rho - minus.rho) / (2.0 * h);
                let d_theta = (plus.theta_rad - minus.theta_rad) / (2.0 * h);
                assert!(
                    (d_rho - m[(0, k)]).abs() < 1e-5 && (d_theta - m[(1, k)]).abs() < 1e-5,
                    "column {k}: fd ({d_rho}, {d_theta}) vs ({}, {})",
                    m[(0, k)],
                    m[(1, k)]
                );
            }
        }
    }

    #[test]
    fn point_interaction_matches_finite_differences() {
        let p = Point3::new(0.2, -0.1, 1.3);
        let m = point_interaction(p.x / p.z, p.y / p.z, p.z);
        let h = 1e-6;
        for k in 0..6 {
            let mut screw = Vector6::zeros();
            screw[k] = 1.0;
            let a = moved(&screw, h) * p;
            let b = moved(&screw, -h) * p;
            let dx = (a.x / a.z - b.x / b.z) / (2.0 * h);
            let dy = (a.y / a.z - b.y / b.z) / (2.0 * h);
            assert!((dx - m[(0, k)]).abs() < 1e-6 && (dy - m[(1, k)]).abs() < 1e-6);
        }
    }

    #[test]
    fn horizontal_centred_line_has_zero_error() {
        let line = CameraLine {
            point: Point3::new(0.0, 0.0, 2.0),
            direction: Vector3::new(1.0, 0.0, 0.5),
        };
        let e = centred_horizontal_error(&line.image().unwrap());
        assert!(e[0].abs() < 1e-12 && e[1].abs() < 1e-12, "{e:?}");
        let through_centre = CameraLine {
            point: Point3::new(0.0, 0.0, 0.0),
            direction: Vector3::new(0.0, 0.0, 1.0),
        };
        assert!(matches!(through_centre.image(), Err(Error::Degenerate(_))));
    }
}
