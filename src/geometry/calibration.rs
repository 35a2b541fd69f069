//! Camera calibration files: OpenCV `FileStorage` YAML (`%YAML:1.0`, `!!opencv-matrix`) and
//! ROS `camera_info` YAML, read into a [`CalibratedCamera`]; OpenCV's format written.
//!
//! Both formats name the same fields (`image_width`, `image_height`, `camera_matrix`,
//! `distortion_coefficients`, optionally `distortion_model`), so one reader takes either. The
//! reader is a small hand parser of the YAML subset these files use (block mappings, scalars,
//! flow sequences that may span lines, comments, tags, directives): general YAML crates refuse
//! OpenCV's `%YAML:1.0` header, and this keeps the geometry free of heavy dependencies. Every
//! failure is [`Error::Calibration`] naming the file and the field.
//!
//! `distortion_model`: `plumb_bob` / `radtan` / `radial-tangential` (k1, k2, p1, p2[, k3]),
//! `equidistant` / `fisheye` (k1..k4), `none`. Without it, 0 coefficients mean none and 4 or 5
//! mean plumb bob (OpenCV's default model). More than 5 (OpenCV's rational model) are accepted
//! only when the extra ones are zero.

use std::path::{Path, PathBuf};

use super::camera::PinholeCamera;
use super::distortion::{CalibratedCamera, Distortion};
use crate::{Error, Result};

/// A parsed YAML node of the subset.
#[derive(Debug, Clone, PartialEq)]
enum Node {
    Scalar(String),
    Seq(Vec<String>),
    Map(Vec<(String, Node)>),
}

struct Line<'a> {
    number: usize,
    indent: usize,
    text: &'a str,
}

fn strip_comment(line: &str) -> &str {
    // A '#' starts a comment at the line start or after whitespace (YAML's rule).
    let bytes = line.as_bytes();
    let start = bytes
        .iter()
        .enumerate()
        .position(|(i, &b)| b == b'#' && (i == 0 || bytes[i - 1].is_ascii_whitespace()));
    start.map_or(line, |i| &line[..i])
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    if s.len() >= 2
        && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\'')))
    {
        s[1..s.len() - 1].to_string()
    } else {
        s.to_string()
    }
}

struct Parser<'a> {
    lines: Vec<Line<'a>>,
    pos: usize,
    path: PathBuf,
}

impl<'a> Parser<'a> {
    fn new(text: &'a str, path: &Path) -> Self {
        let lines = text
            .lines()
            .enumerate()
            .filter_map(|(i, raw)| {
                let body = strip_comment(raw).trim_end();
                let trimmed = body.trim_start();
                if trimmed.is_empty()
                    || trimmed.starts_with('%')
                    || trimmed == "---"
                    || trimmed == "..."
                {
                    return None;
                }
                Some(Line {
                    number: i + 1,
                    indent: body.len() - trimmed.len(),
                    text: trimmed,
                })
            })
            .collect();
        Self {
            lines,
            pos: 0,
            path: path.to_path_buf(),
        }
    }

    fn error(&self, field: &str, message: String) -> Error {
        Error::Calibration {
            path: self.path.clone(),
            field: field.to_string(),
            message,
        }
    }

    /// A block mapping whose keys sit at `indent`.
    fn mapping(&mut self, indent: usize, parent: &str) -> Result<Vec<(String, Node)>> {
        let mut out = Vec::new();
        while self.pos < self.lines.len() {
            let line = &self.lines[self.pos];
            if line.indent < indent {
                break;
            }
            let (number, text) = (line.number, line.text);
            if line.indent > indent {
                return Err(self.error(parent, format!("line {number}: unexpected indentation")));
            }
            if text.starts_with('-') {
                return Err(self.error(
                    parent,
                    format!("line {number}: block sequences are not supported; write [a, b, ...]"),
                ));
            }
            let Some(colon) = text.find(':') else {
                return Err(self.error(parent, format!("line {number}: expected `key: value`")));
            };
            let key = unquote(&text[..colon]);
            let mut value = text[colon + 1..].trim();
            if value.starts_with("!!") || value.starts_with('!') {
                // A tag (`!!opencv-matrix`): the type is implied by the field.
                value = value
                    .split_once(char::is_whitespace)
                    .map_or("", |(_, v)| v.trim());
            }
            self.pos += 1;
            let node = if value.is_empty() {
                let child = self.lines.get(self.pos).map(|l| l.indent);
                match child {
                    Some(c) if c > indent => Node::Map(self.mapping(c, &key)?),
                    _ => Node::Scalar(String::new()),
                }
            } else if value.starts_with('[') {
                self.flow_sequence(value, number, &key)?
            } else if value.starts_with('{') {
                return Err(self.error(
                    &key,
                    format!("line {number}: flow mappings are not supported"),
                ));
            } else {
                Node::Scalar(unquote(value))
            };
            out.push((key, node));
        }
        Ok(out)
    }

    /// `[a, b, ...]`, continued on the following lines until the closing bracket.
    fn flow_sequence(&mut self, first: &str, number: usize, key: &str) -> Result<Node> {
        let mut text = first.to_string();
        while !text.contains(']') {
            let Some(line) = self.lines.get(self.pos) else {
                return Err(self.error(key, format!("line {number}: sequence has no closing `]`")));
            };
            text.push(' ');
            text.push_str(line.text);
            self.pos += 1;
        }
        let close = text.find(']').unwrap_or(text.len());
        if !text[close + 1..].trim().is_empty() {
            return Err(self.error(key, format!("line {number}: text after `]`")));
        }
        let inner = &text[1..close];
        let items = if inner.trim().is_empty() {
            vec![]
        } else {
            inner.split(',').map(unquote).collect()
        };
        Ok(Node::Seq(items))
    }
}

fn find<'n>(map: &'n [(String, Node)], key: &str) -> Option<&'n Node> {
    map.iter().find(|(k, _)| k == key).map(|(_, v)| v)
}

struct Fields<'a> {
    root: Vec<(String, Node)>,
    parser: &'a Parser<'a>,
}

impl Fields<'_> {
    fn error(&self, field: &str, message: impl Into<String>) -> Error {
        self.parser.error(field, message.into())
    }

    fn scalar(&self, key: &str) -> Result<Option<&str>> {
        match find(&self.root, key) {
            None => Ok(None),
            Some(Node::Scalar(s)) => Ok(Some(s)),
            Some(_) => Err(self.error(key, "expected a single value")),
        }
    }

    fn size(&self, key: &str) -> Result<u32> {
        let s = self
            .scalar(key)?
            .ok_or_else(|| self.error(key, "missing"))?;
        match s.parse::<u32>() {
            Ok(v) if v > 0 => Ok(v),
            _ => Err(self.error(key, format!("expected a positive integer, got {s:?}"))),
        }
    }

    /// A matrix field `{rows, cols, data: [...]}` (OpenCV's `dt` ignored): its data, checked
    /// against rows × cols.
    fn matrix(&self, key: &str) -> Result<Option<(usize, usize, Vec<f64>)>> {
        let map = match find(&self.root, key) {
            None => return Ok(None),
            Some(Node::Map(m)) => m,
            Some(_) => return Err(self.error(key, "expected a mapping with rows, cols and data")),
        };
        let dim = |name: &str| -> Result<usize> {
            match find(map, name) {
                Some(Node::Scalar(s)) => s.parse::<usize>().map_err(|_| {
                    self.error(&format!("{key}.{name}"), format!("not an integer: {s:?}"))
                }),
                _ => Err(self.error(&format!("{key}.{name}"), "missing")),
            }
        };
        let (rows, cols) = (dim("rows")?, dim("cols")?);
        let data = match find(map, "data") {
            Some(Node::Seq(items)) => items
                .iter()
                .map(|s| {
                    s.trim()
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| {
                            self.error(
                                &format!("{key}.data"),
                                format!("not a finite number: {s:?}"),
                            )
                        })
                })
                .collect::<Result<Vec<f64>>>()?,
            _ => return Err(self.error(&format!("{key}.data"), "missing (expected [a, b, ...])")),
        };
        if data.len() != rows * cols {
            return Err(self.error(
                &format!("{key}.data"),
                format!("{} values for a {rows}×{cols} matrix", data.len()),
            ));
        }
        Ok(Some((rows, cols, data)))
    }
}

/// Parses an OpenCV or ROS calibration YAML; `path` names the source in errors.
pub fn parse_calibration(text: &str, path: &Path) -> Result<CalibratedCamera> {
    let mut parser = Parser::new(text, path);
    let root = parser.mapping(0, "(top level)")?;
    let fields = Fields {
        root,
        parser: &parser,
    };
    let width = fields.size("image_width")?;
    let height = fields.size("image_height")?;
    let (rows, cols, k) = fields
        .matrix("camera_matrix")?
        .ok_or_else(|| fields.error("camera_matrix", "missing"))?;
    if (rows, cols) != (3, 3) {
        return Err(fields.error("camera_matrix", format!("must be 3×3, got {rows}×{cols}")));
    }
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(fields.error(
            "camera_matrix",
            format!("must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew), got {k:?}"),
        ));
    }
    let pinhole = PinholeCamera::new(k[0], k[4], k[2], k[5], width, height)
        .map_err(|e| fields.error("camera_matrix", e.to_string()))?;
    let coeffs = match fields.matrix("distortion_coefficients")? {
        Some((_, _, d)) => d,
        None => vec![],
    };
    let model = fields
        .scalar("distortion_model")?
        .map(str::to_ascii_lowercase);
    let bad_count = |want: &str| {
        fields.error(
            "distortion_coefficients",
            format!("{} coefficients; the model needs {want}", coeffs.len()),
        )
    };
    let distortion = match model.as_deref() {
        None
        | Some("plumb_bob")
        | Some("radtan")
        | Some("radial-tangential")
        | Some("radial_tangential")
            if model.is_some() || !coeffs.is_empty() =>
        {
            if coeffs.len() < 4 {
                return Err(bad_count("4 or 5 (k1, k2, p1, p2[, k3])"));
            }
            if coeffs.len() > 5 && coeffs[5..].iter().any(|&c| c != 0.0) {
                return Err(fields.error(
                    "distortion_coefficients",
                    "coefficients past k3 (the rational model) are not supported".to_string(),
                ));
            }
            Distortion::RadialTangential {
                k1: coeffs[0],
                k2: coeffs[1],
                p1: coeffs[2],
                p2: coeffs[3],
                k3: coeffs.get(4).copied().unwrap_or(0.0),
            }
        }
        None | Some("none") => {
            if coeffs.iter().any(|&c| c != 0.0) {
                return Err(bad_count("none for model `none`"));
            }
            Distortion::None
        }
        Some("equidistant") | Some("fisheye") => {
            if coeffs.len() != 4 {
                return Err(bad_count("4 (k1..k4)"));
            }
            Distortion::Equidistant {
                k1: coeffs[0],
                k2: coeffs[1],
                k3: coeffs[2],
                k4: coeffs[3],
            }
        }
        Some(other) => {
            return Err(fields.error(
                "distortion_model",
                format!("unsupported model {other:?} (plumb_bob, equidistant or none)"),
            ))
        }
    };
    CalibratedCamera::new(pinhole, distortion)
        .map_err(|e| fields.error("distortion_coefficients", e.to_string()))
}

/// The largest calibration file read: these files are a few hundred bytes, and a device path
/// or a runaway file must fail with a message rather than fill memory.
const MAX_CALIBRATION_BYTES: u64 = 1 << 20;

/// Reads a calibration file.
pub fn read_calibration(path: &Path) -> Result<CalibratedCamera> {
    use std::io::Read;
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .map_err(io)?
        .take(MAX_CALIBRATION_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_CALIBRATION_BYTES {
        return Err(Error::Calibration {
            path: path.to_path_buf(),
            field: "(file)".into(),
            message: "larger than 1 MiB: not a calibration file".into(),
        });
    }
    let text = std::str::from_utf8(&bytes).map_err(|e| Error::Calibration {
        path: path.to_path_buf(),
        field: "(file)".into(),
        message: format!("not UTF-8 text: {e}"),
    })?;
    parse_calibration(text, path)
}

/// The camera as an OpenCV `FileStorage` YAML file, plus `distortion_model` (which OpenCV
/// ignores and this reader needs for a fisheye lens). Numbers are written in Rust's shortest
/// round-trip form, so reading the file back gives the same camera bit for bit.
pub fn opencv_yaml(camera: &CalibratedCamera) -> String {
    let p = &camera.pinhole;
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let coeffs = camera.distortion.coefficients();
    let mut out = format!(
        "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\ncamera_matrix: !!opencv-matrix\n   \
         rows: 3\n   cols: 3\n   dt: d\n   data: [ {} ]\n",
        p.width,
        p.height,
        list(&[p.fx, 0.0, p.cx, 0.0, p.fy, p.cy, 0.0, 0.0, 1.0])
    );
    if !coeffs.is_empty() {
        out.push_str(&format!(
            "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: {}\n   dt: d\n   \
             data: [ {} ]\n",
            coeffs.len(),
            list(&coeffs)
        ));
    }
    out.push_str(&format!("distortion_model: {}\n", camera.distortion.name()));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comments_tags_and_multiline_sequences() {
        let text = "%YAML:1.0\n---\n# a comment\nimage_width: 10 # trailing\nimage_height: 8\n\
                    camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [ 5., 0., 4.5,\n    0., 5., 3.5, 0., 0., 1. ]\n";
        let cam = parse_calibration(text, Path::new("x.yaml")).unwrap();
        assert_eq!(cam.distortion, Distortion::None);
        assert_eq!((cam.pinhole.fx, cam.pinhole.cy), (5.0, 3.5));
    }
}
