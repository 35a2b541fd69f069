//! Step-by-step record of a closed-loop run: time, true state, commands, phase and any number of
//! named scalar measurements. Generic over the robot: the state and command columns are named
//! when the recording is created (a planar base, a manipulator's joints, ...), so the CSV writer
//! and the plots work for every law.

use std::io::Write;
use std::path::Path;

use crate::{Error, Result};

/// One control step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// Simulated time at the step's start (s).
    pub time_s: f64,
    /// True state, one value per `Recording::state_names` entry (scoring only, never fed back).
    pub state: Vec<f64>,
    /// Command applied during this step, one value per `Recording::command_names` entry.
    pub command: Vec<f64>,
    /// Phase or mode of the law during this step.
    pub phase: String,
    /// Named measurements (epipoles, costs, errors...). A name absent from a step, or a NaN,
    /// means "not available at this step".
    pub series: Vec<(String, f64)>,
}

/// A run: column names plus the steps, in time order.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    state_names: Vec<String>,
    command_names: Vec<String>,
    steps: Vec<StepRecord>,
}

impl Recording {
    /// An empty recording with these state and command column names.
    pub fn new<S: AsRef<str>>(state_names: &[S], command_names: &[S]) -> Self {
        Self {
            state_names: state_names.iter().map(|s| s.as_ref().to_string()).collect(),
            command_names: command_names
                .iter()
                .map(|s| s.as_ref().to_string())
                .collect(),
            steps: Vec::new(),
        }
    }

    /// Appends a step; its state and command must match the column names and time must not go
    /// backwards.
    pub fn push(&mut self, step: StepRecord) -> Result<()> {
        if step.state.len() != self.state_names.len() {
            return Err(Error::InvalidInput(format!(
                "step has {} state values, the recording has {} state columns",
                step.state.len(),
                self.state_names.len()
            )));
        }
        if step.command.len() != self.command_names.len() {
            return Err(Error::InvalidInput(format!(
                "step has {} command values, the recording has {} command columns",
                step.command.len(),
                self.command_names.len()
            )));
        }
        if let Some(last) = self.steps.last() {
            if step.time_s.is_nan() || step.time_s < last.time_s {
                return Err(Error::InvalidInput(format!(
                    "step time {} is before the previous step's {}",
                    step.time_s, last.time_s
                )));
            }
        }
        self.steps.push(step);
        Ok(())
    }

    /// The steps, in time order.
    pub fn steps(&self) -> &[StepRecord] {
        &self.steps
    }

    /// Names of the true-state columns.
    pub fn state_names(&self) -> &[String] {
        &self.state_names
    }

    /// Names of the command columns.
    pub fn command_names(&self) -> &[String] {
        &self.command_names
    }

    /// Names of the measurement series, in order of first appearance.
    pub fn series_names(&self) -> Vec<String> {
        let mut names: Vec<String> = Vec::new();
        for step in &self.steps {
            for (name, _) in &step.series {
                if !names.iter().any(|n| n == name) {
                    names.push(name.clone());
                }
            }
        }
        names
    }

    /// (time, value) of a measurement series, finite values only.
    pub fn series(&self, name: &str) -> Vec<(f64, f64)> {
        self.steps
            .iter()
            .filter_map(|s| {
                s.series
                    .iter()
                    .find(|(n, _)| n == name)
                    .map(|(_, v)| (s.time_s, *v))
            })
            .filter(|(_, v)| v.is_finite())
            .collect()
    }

    /// (time, value) of a state column; empty if the name is unknown.
    pub fn state_series(&self, name: &str) -> Vec<(f64, f64)> {
        match self.state_names.iter().position(|n| n == name) {
            Some(i) => self.steps.iter().map(|s| (s.time_s, s.state[i])).collect(),
            None => Vec::new(),
        }
    }

    /// (time, value) of a command column; empty if the name is unknown.
    pub fn command_series(&self, name: &str) -> Vec<(f64, f64)> {
        match self.command_names.iter().position(|n| n == name) {
            Some(i) => self
                .steps
                .iter()
                .map(|s| (s.time_s, s.command[i]))
                .collect(),
            None => Vec::new(),
        }
    }

    /// Phases in order of first appearance.
    pub fn phase_names(&self) -> Vec<String> {
        let mut names: Vec<String> = Vec::new();
        for step in &self.steps {
            if !names.contains(&step.phase) {
                names.push(step.phase.clone());
            }
        }
        names
    }

    /// Contiguous runs of one phase as (phase, start time, end time). A step lasts until the next
    /// step; the last step lasts one typical step.
    pub fn phase_spans(&self) -> Vec<(String, f64, f64)> {
        let mut spans: Vec<(String, f64, f64)> = Vec::new();
        let last_dt = self.typical_step_s();
        for (i, step) in self.steps.iter().enumerate() {
            let end = self
                .steps
                .get(i + 1)
                .map_or(step.time_s + last_dt, |n| n.time_s);
            match spans.last_mut() {
                Some(span) if span.0 == step.phase => span.2 = end,
                _ => spans.push((step.phase.clone(), step.time_s, end)),
            }
        }
        spans
    }

    /// Total time spent in each phase, in order of first appearance.
    pub fn phase_durations(&self) -> Vec<(String, f64)> {
        let mut out: Vec<(String, f64)> = Vec::new();
        for (phase, start, end) in self.phase_spans() {
            match out.iter_mut().find(|(p, _)| *p == phase) {
                Some(entry) => entry.1 += end - start,
                None => out.push((phase, end - start)),
            }
        }
        out
    }

    fn typical_step_s(&self) -> f64 {
        if self.steps.len() < 2 {
            return 0.0;
        }
        let first = self.steps[0].time_s;
        let last = self.steps[self.steps.len() - 1].time_s;
        (last - first) / (self.steps.len() - 1) as f64
    }

    /// Writes the steps as CSV: time_s, state columns, command columns, phase, series columns
    /// (empty cell where a series has no value at that step). The file is written whole or not
    /// at all (a temporary file beside it, then a rename).
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        let io_err = |source| Error::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut out: Vec<u8> = Vec::new();
        let series_names = self.series_names();
        let mut header = vec!["time_s".to_string()];
        header.extend(self.state_names.iter().cloned());
        header.extend(self.command_names.iter().cloned());
        header.push("phase".to_string());
        header.extend(series_names.iter().cloned());
        writeln!(out, "{}", header.join(",")).map_err(io_err)?;
        for step in &self.steps {
            let mut row = vec![format!("{}", step.time_s)];
            row.extend(step.state.iter().map(|v| format!("{v}")));
            row.extend(step.command.iter().map(|v| format!("{v}")));
            row.push(step.phase.replace(',', ";"));
            for name in &series_names {
                let cell = step
                    .series
                    .iter()
                    .find(|(n, _)| n == name)
                    .filter(|(_, v)| v.is_finite())
                    .map_or(String::new(), |(_, v)| format!("{v}"));
                row.push(cell);
            }
            writeln!(out, "{}", row.join(",")).map_err(io_err)?;
        }
        super::outputs::write_atomic(path, &out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(t: f64, phase: &str) -> StepRecord {
        StepRecord {
            time_s: t,
            state: vec![t, 2.0 * t],
            command: vec![1.0],
            phase: phase.into(),
            series: vec![("e".into(), t * 10.0)],
        }
    }

    #[test]
    fn phases_durations_and_bad_steps() {
        let mut rec = Recording::new(&["x", "z"], &["v"]);
        for (i, p) in ["a", "a", "b", "b", "b", "a"].iter().enumerate() {
            rec.push(step(i as f64 * 0.5, p)).unwrap();
        }
        let d = rec.phase_durations();
        assert_eq!(d, vec![("a".to_string(), 1.5), ("b".to_string(), 1.5)]);
        assert_eq!(rec.phase_spans().len(), 3);
        assert_eq!(rec.series("e").len(), 6);
        assert_eq!(rec.state_series("z")[2], (1.0, 2.0));
        assert!(rec.push(step(0.1, "a")).is_err());
        let mut short = step(9.0, "a");
        short.state.pop();
        assert!(rec.push(short).is_err());
    }
}
