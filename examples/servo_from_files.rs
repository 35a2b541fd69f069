//! Integrating episervo into your own robot loop: your frame source, your robot, the pipeline
//! built once, one `step` per frame. No simulator types: replace `FileSequence` with your
//! camera driver and `LoggingRobot` with your motor driver.
//!
//! ```sh
//! cargo run --release --example servo_from_files              # the bundled sequence
//! cargo run --release --example servo_from_files -- GOAL.png FRAME_DIR [cpu|gpu|auto]
//! ```
//!
//! The bundled sequence (`data/sequence/`, written by `examples/render_sequence.rs`) is what a
//! holonomic robot's camera saw while approaching its goal view of a few boxes.

use std::path::{Path, PathBuf};

use episervo::control::auto_epipolar::{AutoEpipolar, AutoEpipolarGains};
use episervo::control::ServoCommand;
use episervo::pipeline::{PipelineConfig, ServoPipeline};
use episervo::vision::frontend::{Backend, Frontend};
use episervo::vision::FrontendConfig;
use episervo::{Error, Result};
use image::GrayImage;

/// Where frames come from: a camera driver in a real robot.
trait FrameSource {
    /// The next frame, or `None` when the stream ends.
    fn next_frame(&mut self) -> Result<Option<GrayImage>>;
}

/// Where commands go: the robot's motor driver.
trait Robot {
    fn send(&mut self, command: ServoCommand) -> Result<()>;
}

/// Frames from image files of a directory, in name order.
struct FileSequence {
    paths: Vec<PathBuf>,
    next: usize,
}

impl FileSequence {
    fn open(dir: &Path) -> Result<Self> {
        let io = |source| Error::Io {
            path: dir.to_path_buf(),
            source,
        };
        let mut paths = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(io)? {
            let path = entry.map_err(io)?.path();
            let is_image = path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e, "png" | "jpg" | "jpeg"));
            if is_image {
                paths.push(path);
            }
        }
        paths.sort();
        Ok(Self { paths, next: 0 })
    }
}

impl FrameSource for FileSequence {
    fn next_frame(&mut self) -> Result<Option<GrayImage>> {
        let Some(path) = self.paths.get(self.next) else {
            return Ok(None);
        };
        self.next += 1;
        episervo::imageio::load_gray(path).map(Some)
    }
}

/// Prints what a motor driver would receive.
struct LoggingRobot;

impl Robot for LoggingRobot {
    fn send(&mut self, command: ServoCommand) -> Result<()> {
        if let ServoCommand::Planar(c) = command {
            println!(
                "    command: forward {:+.3} m/s, lateral {:+.3} m/s, yaw {:+.3} rad/s",
                c.forward_mps, c.lateral_mps, c.yaw_rate_rps
            );
        }
        Ok(())
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sequence");
    let (goal_path, frames_dir) = match args.as_slice() {
        [goal, dir, ..] => (PathBuf::from(goal), PathBuf::from(dir)),
        _ => (data.join("goal.png"), data.join("frames")),
    };
    let backend = match args.get(2).map(String::as_str) {
        Some("gpu") => Backend::Gpu,
        Some("auto") => Backend::Auto,
        _ => Backend::Cpu,
    };

    // Built once: the front end (pipelines and buffers), the estimator settings, the law.
    let frontend = Frontend::new(FrontendConfig::default(), backend)?;
    let law = AutoEpipolar::new(AutoEpipolarGains::default())?;
    let mut pipeline = ServoPipeline::new(frontend, PipelineConfig::default(), Box::new(law))?;
    pipeline.set_goal(&episervo::imageio::load_gray(&goal_path)?)?;

    let mut camera = FileSequence::open(&frames_dir)?;
    let mut robot = LoggingRobot;
    let control_period_s = 0.2; // the camera's 5 Hz
    let mut steps = 0;
    while let Some(frame) = camera.next_frame()? {
        let report = pipeline.step(&frame, control_period_s)?;
        println!(
            "frame {steps}: {} matches, {} inliers, phase {:?}{}",
            report.matches.len(),
            report.inliers(),
            report.phase,
            report
                .hold
                .as_ref()
                .map_or(String::new(), |h| format!(", held: {h}"))
        );
        robot.send(report.command)?;
        steps += 1;
    }
    if steps == 0 {
        return Err(Error::InvalidInput(format!(
            "no image files in {}",
            frames_dir.display()
        )));
    }
    println!("{steps} frames served");
    Ok(())
}
