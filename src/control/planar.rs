//! Planar pose of a camera-carrying base in the goal camera's frame, and the kinematics of the
//! two bases the laws drive: a unicycle (ẋ = v sin θ, ż = v cos θ, θ̇ = ω; paper 000, eq. 1,
//! with its y as our z) and a holonomic base (v_x, v_z, ω in the robot frame; the Nomad XR4000
//! of paper 001). The laws use them for odometry, the simulator to move its robots.

/// Position in the floor plane (x right, z forward) and heading (0 = optical axis along +z,
/// positive toward +x). The camera sits at height y = 0 with its optical axis level.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct PlanarPose {
    /// Position along x, right (m).
    pub x_m: f64,
    /// Position along z, forward (m).
    pub z_m: f64,
    /// Heading (rad): 0 = optical axis along +z, positive toward +x.
    pub heading_rad: f64,
}

impl PlanarPose {
    /// A pose from its position (m) and heading (rad).
    pub fn new(x_m: f64, z_m: f64, heading_rad: f64) -> Self {
        Self {
            x_m,
            z_m,
            heading_rad,
        }
    }

    /// A world point (goal camera frame) in this camera's frame.
    pub fn camera_from_world(&self, world: [f64; 3]) -> [f64; 3] {
        let (s, c) = self.heading_rad.sin_cos();
        let dx = world[0] - self.x_m;
        let dz = world[2] - self.z_m;
        [c * dx - s * dz, world[1], s * dx + c * dz]
    }

    /// Unit vector of the optical axis in the floor plane, (x, z).
    pub fn optical_axis(&self) -> (f64, f64) {
        (self.heading_rad.sin(), self.heading_rad.cos())
    }

    /// Distance between the two positions in the floor plane (m).
    pub fn distance_to(&self, other: &PlanarPose) -> f64 {
        (self.x_m - other.x_m).hypot(self.z_m - other.z_m)
    }

    /// Heading difference wrapped to (−π, π].
    pub fn heading_error_to(&self, other: &PlanarPose) -> f64 {
        wrap_angle(self.heading_rad - other.heading_rad)
    }
}

/// An angle wrapped to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let mut w = a % tau;
    if w > std::f64::consts::PI {
        w -= tau;
    } else if w <= -std::f64::consts::PI {
        w += tau;
    }
    w
}

/// Advances a unicycle by `dt_s` with constant forward speed and heading rate, integrated
/// exactly (an arc of a circle, or a straight segment when ω ≈ 0).
pub fn integrate_unicycle(
    pose: PlanarPose,
    forward_mps: f64,
    yaw_rate_rps: f64,
    dt_s: f64,
) -> PlanarPose {
    let h0 = pose.heading_rad;
    let h1 = h0 + yaw_rate_rps * dt_s;
    let (dx, dz) = if yaw_rate_rps.abs() < 1e-9 {
        let hm = 0.5 * (h0 + h1);
        (forward_mps * dt_s * hm.sin(), forward_mps * dt_s * hm.cos())
    } else {
        let r = forward_mps / yaw_rate_rps;
        (r * (h0.cos() - h1.cos()), r * (h1.sin() - h0.sin()))
    };
    PlanarPose::new(pose.x_m + dx, pose.z_m + dz, h1)
}

/// Advances a holonomic base by `dt_s` with constant body-frame velocities; the body velocity
/// rotates with the heading, integrated exactly.
pub fn integrate_holonomic(
    pose: PlanarPose,
    lateral_mps: f64,
    forward_mps: f64,
    yaw_rate_rps: f64,
    dt_s: f64,
) -> PlanarPose {
    let h0 = pose.heading_rad;
    let h1 = h0 + yaw_rate_rps * dt_s;
    // World velocity = lateral·(cos h, −sin h) + forward·(sin h, cos h); integrate sin/cos of
    // h(t) = h0 + ω t exactly over the step.
    let (int_sin, int_cos) = if yaw_rate_rps.abs() < 1e-9 {
        let hm = 0.5 * (h0 + h1);
        (hm.sin() * dt_s, hm.cos() * dt_s)
    } else {
        (
            (h0.cos() - h1.cos()) / yaw_rate_rps,
            (h1.sin() - h0.sin()) / yaw_rate_rps,
        )
    };
    let dx = lateral_mps * int_cos + forward_mps * int_sin;
    let dz = -lateral_mps * int_sin + forward_mps * int_cos;
    PlanarPose::new(pose.x_m + dx, pose.z_m + dz, h1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_matches_fine_euler_integration() {
        let start = PlanarPose::new(0.3, -2.0, 0.4);
        let exact = integrate_unicycle(start, 0.5, -0.7, 1.0);
        let mut p = start;
        let n = 100_000;
        for _ in 0..n {
            let h = p.heading_rad;
            p.x_m += 0.5 * h.sin() / n as f64;
            p.z_m += 0.5 * h.cos() / n as f64;
            p.heading_rad += -0.7 / n as f64;
        }
        assert!((exact.x_m - p.x_m).abs() < 1e-5);
        assert!((exact.z_m - p.z_m).abs() < 1e-5);
        assert!((exact.heading_rad - p.heading_rad).abs() < 1e-9);
    }

    #[test]
    fn pure_lateral_moves_along_camera_x() {
        let p = integrate_holonomic(PlanarPose::new(0.0, 0.0, 0.5), 1.0, 0.0, 0.0, 2.0);
        assert!((p.x_m - 2.0 * 0.5f64.cos()).abs() < 1e-12);
        assert!((p.z_m + 2.0 * 0.5f64.sin()).abs() < 1e-12);
        let q = integrate_holonomic(PlanarPose::new(0.0, 0.0, 0.0), 0.2, 0.3, 0.9, 1.5);
        let mut e = PlanarPose::new(0.0, 0.0, 0.0);
        let n = 100_000;
        let dt = 1.5 / n as f64;
        for _ in 0..n {
            let h = e.heading_rad;
            e.x_m += (0.2 * h.cos() + 0.3 * h.sin()) * dt;
            e.z_m += (-0.2 * h.sin() + 0.3 * h.cos()) * dt;
            e.heading_rad += 0.9 * dt;
        }
        assert!((q.x_m - e.x_m).abs() < 1e-5 && (q.z_m - e.z_m).abs() < 1e-5);
    }
}
