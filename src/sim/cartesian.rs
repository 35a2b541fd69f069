//! A 3-DOF Cartesian robot: the end-effector position integrates the commanded velocity,
//! `ṙ = u` (paper 002, eq. 1), within an axis-aligned workspace.

use nalgebra::{Point3, Vector3};

/// The robot's state: where its end effector is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CartesianRobot {
    /// End-effector position (world frame, m).
    pub position: Point3<f64>,
}

impl CartesianRobot {
    /// A robot with its end effector at `position`.
    pub fn new(position: Point3<f64>) -> Self {
        Self { position }
    }

    /// One explicit Euler step of `ṙ = u` (exact for a velocity held over the step).
    pub fn step(&mut self, velocity_m_s: &Vector3<f64>, dt_s: f64) {
        self.position += velocity_m_s * dt_s;
    }
}

/// An axis-aligned box of reachable positions.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Workspace {
    /// Lowest corner (world frame, m).
    pub min: [f64; 3],
    /// Highest corner (world frame, m).
    pub max: [f64; 3],
}

impl Workspace {
    /// Whether `p` lies in the box (faces included).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }

    /// The point at fractions `u ∈ [0, 1]³` of the box.
    pub fn lerp(&self, u: [f64; 3]) -> Point3<f64> {
        Point3::new(
            self.min[0] + u[0] * (self.max[0] - self.min[0]),
            self.min[1] + u[1] * (self.max[1] - self.min[1]),
            self.min[2] + u[2] * (self.max[2] - self.min[2]),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrates_velocity() {
        let mut robot = CartesianRobot::new(Point3::new(0.1, 0.2, 0.3));
        robot.step(&Vector3::new(1.0, -2.0, 0.5), 0.1);
        assert!((robot.position - Point3::new(0.2, 0.0, 0.35)).norm() < 1e-15);
        let ws = Workspace {
            min: [0.0; 3],
            max: [1.0; 3],
        };
        assert!(ws.contains(&robot.position));
        assert!(!ws.contains(&Point3::new(0.0, 1.5, 0.0)));
    }
}
