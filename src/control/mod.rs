//! Control laws: one file per law behind a shared `Controller` trait. No GPU types.
//!
//! A law sees only what a camera gives it: the matched pixels of the current and the desired
//! image (`Observation`). It never sees the true pose; the simulator keeps that for scoring.

pub mod auto_epipolar;
pub mod landmark_fov;
pub mod measure;
pub mod nonholonomic_epipole;
pub mod planar;
// Manipulator laws (issue 5).
pub mod bayes_depth;
pub mod binocular;
pub mod epipolar_search;
pub mod line_feature;
pub mod posed_camera;

use crate::Result;

/// What the camera gives a law at one control step: matched pixels, `current[i] ↔ desired[i]`
/// (some matches may be wrong), and the image size.
#[derive(Debug, Clone, Default)]
pub struct Observation {
    /// Time since the start of the run (s).
    pub time_s: f64,
    /// Matched pixels in the current image (px).
    pub current: Vec<[f64; 2]>,
    /// The same matches in the desired (goal) image (px), `desired[i] ↔ current[i]`.
    pub desired: Vec<[f64; 2]>,
    /// Image width (px).
    pub image_width: u32,
    /// Image height (px).
    pub image_height: u32,
}

/// A planar base's velocity command in the robot (camera) frame. A unicycle uses only
/// `forward_mps` and `yaw_rate_rps`; a holonomic base uses all three.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Command {
    /// Along the optical axis (z), m/s.
    pub forward_mps: f64,
    /// Sideways, toward the camera's +x (right), m/s.
    pub lateral_mps: f64,
    /// Heading rate, rad/s; positive turns the optical axis toward +x.
    pub yaw_rate_rps: f64,
}

impl Command {
    /// The zero command: standstill.
    pub const ZERO: Command = Command {
        forward_mps: 0.0,
        lateral_mps: 0.0,
        yaw_rate_rps: 0.0,
    };

    /// Each component clamped to ±its limit (limits > 0).
    pub fn saturated(self, max_speed_mps: f64, max_yaw_rate_rps: f64) -> Command {
        Command {
            forward_mps: self.forward_mps.clamp(-max_speed_mps, max_speed_mps),
            lateral_mps: self.lateral_mps.clamp(-max_speed_mps, max_speed_mps),
            yaw_rate_rps: self.yaw_rate_rps.clamp(-max_yaw_rate_rps, max_yaw_rate_rps),
        }
    }
}

/// A command of any of the robots the laws drive: a planar base, a 3-DOF Cartesian point
/// (an end effector), or a 6-DOF camera twist. What a pipeline hands the robot's driver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ServoCommand {
    /// Velocity of a planar base (see [`Command`]).
    Planar(Command),
    /// Velocity of a point (the end effector), m/s, in the world (robot base) frame.
    Point {
        /// x, y, z components (m/s).
        velocity_mps: [f64; 3],
    },
    /// Camera twist in the camera frame: linear m/s and angular rad/s.
    Twist {
        /// x, y, z components (m/s).
        linear_mps: [f64; 3],
        /// x, y, z components (rad/s).
        angular_rps: [f64; 3],
    },
}

impl ServoCommand {
    /// The zero command of the same kind.
    pub fn zeroed(self) -> ServoCommand {
        match self {
            ServoCommand::Planar(_) => ServoCommand::Planar(Command::ZERO),
            ServoCommand::Point { .. } => ServoCommand::Point {
                velocity_mps: [0.0; 3],
            },
            ServoCommand::Twist { .. } => ServoCommand::Twist {
                linear_mps: [0.0; 3],
                angular_rps: [0.0; 3],
            },
        }
    }
}

impl From<Command> for ServoCommand {
    fn from(c: Command) -> Self {
        ServoCommand::Planar(c)
    }
}

/// What a law returns at each step.
#[derive(Debug, Clone, Default)]
pub struct ControlOutput {
    /// Velocity command for the planar base; zero when `halt` is set.
    pub command: Command,
    /// Measurements the law computed (epipoles, costs, estimates), for the recorder and plots.
    pub signals: Vec<(&'static str, f64)>,
    /// Set when the law cannot go on (too few features, degenerate geometry): the runner
    /// applies a zero command and ends the run with this reason.
    pub halt: Option<String>,
}

impl ControlOutput {
    /// A halted output: zero command, the given signals and the reason.
    pub fn halt(reason: impl Into<String>, signals: Vec<(&'static str, f64)>) -> Self {
        Self {
            command: Command::ZERO,
            signals,
            halt: Some(reason.into()),
        }
    }
}

/// A visual servoing law: observation in, velocity command out, phase visible.
pub trait Controller {
    /// One control step; `dt_s` is the control period.
    fn step(&mut self, observation: &Observation, dt_s: f64) -> Result<ControlOutput>;
    /// The current phase or mode, for recording and plots.
    fn phase(&self) -> &'static str;
    /// True once the law has reached its goal condition and commands zero.
    fn finished(&self) -> bool;
}

/// Checks that every named gain is finite and > 0.
pub(crate) fn check_positive(gains: &[(&str, f64)]) -> Result<()> {
    for (name, value) in gains {
        if !(value.is_finite() && *value > 0.0) {
            return Err(crate::Error::InvalidConfig(format!(
                "gain {name} must be finite and > 0, got {value}"
            )));
        }
    }
    Ok(())
}
