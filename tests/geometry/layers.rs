//! One-way layers (issue 12, docs/architecture.md "Modules and who may import whom"): every
//! `crate::` path (and `super::` path that leaves its top-level module) in `src/` names only
//! modules its own module may import. A lower layer importing a higher one fails here, on CPU-only
//! CI, before the `--no-default-features` build would.
//!
//! It reads the sources as text: comments are dropped, `use crate::{a::x, b}` groups are split,
//! and the first path segment after `crate::` is the module imported (`crate::Error` and
//! `crate::Result` are `error`'s). The binary (`src/main.rs`, `src/cli/`) sits on top and uses
//! `episervo::` paths, so it is not checked.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Each top-level module of the library and what it may import (besides itself). A new module
/// must be added here, at its layer.
const ALLOWED: &[(&str, &[&str])] = &[
    ("error", &[]),
    ("gpu", &["error"]),
    ("geometry", &["error"]),
    ("control", &["geometry", "error"]),
    ("vision", &["gpu", "geometry", "error"]),
    ("render", &["gpu", "geometry", "error"]),
    ("outputs", &["error"]),
    ("imageio", &["benchdata", "error"]),
    ("benchdata", &["imageio", "error"]),
    ("groundtruth", &["geometry", "error"]),
    ("overlay", &["outputs", "error"]),
    (
        "pipeline",
        &["vision", "geometry", "control", "gpu", "error"],
    ),
    // Test-only (`#[cfg(test)]`): naga checks of the shaders the stages load.
    ("shader_tests", &["vision", "render", "error"]),
    (
        "sim",
        &[
            "control",
            "geometry",
            "gpu",
            "vision",
            "render",
            "pipeline",
            "outputs",
            "overlay",
            "imageio",
            "benchdata",
            "groundtruth",
            "error",
        ],
    ),
];

/// The library's root items that live in a module: `crate::Error` is `error`'s.
fn module_of_root_item(name: &str) -> &str {
    match name {
        "Error" | "Result" => "error",
        other => other,
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("src/ is readable") {
        let path = entry.expect("readable entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The source without comments (line, block and doc comments), so that a doc link to a higher
/// layer is not an import. String literals are kept as they are (none holds `crate::`).
fn strip_comments(source: &str) -> String {
    let bytes = source.as_bytes();
    let mut out = String::with_capacity(source.len());
    let mut i = 0;
    let mut in_string = false;
    while i < bytes.len() {
        let c = bytes[i];
        if in_string {
            if c == b'\\' {
                i += 2;
                continue;
            }
            if c == b'"' {
                in_string = false;
            }
            out.push(c as char);
            i += 1;
        } else if c == b'"' {
            in_string = true;
            out.push('"');
            i += 1;
        } else if bytes[i..].starts_with(b"//") {
            while i < bytes.len() && bytes[i] != b'\n' {
                i += 1;
            }
        } else if bytes[i..].starts_with(b"/*") {
            let mut depth = 0;
            while i < bytes.len() {
                if bytes[i..].starts_with(b"/*") {
                    depth += 1;
                    i += 2;
                } else if bytes[i..].starts_with(b"*/") {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else {
            // Non-ASCII text outside comments and strings does not occur in paths; keep it.
            let ch = source[i..].chars().next().expect("char boundary");
            out.push(ch);
            i += ch.len_utf8();
        }
    }
    out
}

fn identifier_at(text: &str) -> &str {
    let end = text
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(text.len());
    &text[..end]
}

/// The first segment of every item of a use-tree group `{a::x, b, c::{..}}` (text after `{`).
fn group_heads(text: &str) -> Vec<String> {
    let mut heads = Vec::new();
    let mut depth = 0;
    let mut at_item_start = true;
    for (i, c) in text.char_indices() {
        match c {
            '{' => {
                depth += 1;
                at_item_start = false;
            }
            '}' if depth == 0 => break,
            '}' => depth -= 1,
            ',' if depth == 0 => at_item_start = true,
            c if c.is_whitespace() => {}
            _ if at_item_start => {
                let id = identifier_at(&text[i..]);
                if !id.is_empty() {
                    heads.push(id.to_string());
                }
                at_item_start = false;
            }
            _ => {}
        }
    }
    heads
}

/// The top-level modules a file's code names through `crate::` (or `super::` paths that reach
/// the crate root), with the line of each.
fn imported_modules(code: &str, file_depth: usize) -> Vec<(String, usize)> {
    let mut found = Vec::new();
    let line_of = |offset: usize| code[..offset].matches('\n').count() + 1;
    let mut push = |rest: &str, offset: usize| {
        if let Some(group) = rest.strip_prefix('{') {
            for head in group_heads(group) {
                found.push((module_of_root_item(&head).to_string(), line_of(offset)));
            }
        } else {
            let id = identifier_at(rest);
            if !id.is_empty() && id != "self" {
                found.push((module_of_root_item(id).to_string(), line_of(offset)));
            }
        }
    };
    for (offset, _) in code.match_indices("crate::") {
        let preceded_by_ident = code[..offset]
            .chars()
            .next_back()
            .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$');
        if !preceded_by_ident {
            push(&code[offset + "crate::".len()..], offset);
        }
    }
    // `super::` chains: a file at depth d (src/x.rs is 1, src/x/y.rs is 2) reaches the crate
    // root with d of them. Inline modules are not tracked, which only makes this stricter.
    for (offset, _) in code.match_indices("super::") {
        let preceded = code[..offset]
            .chars()
            .next_back()
            .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':');
        if preceded {
            continue;
        }
        let mut rest = &code[offset..];
        let mut supers = 0;
        while let Some(r) = rest.strip_prefix("super::") {
            supers += 1;
            rest = r;
        }
        if supers >= file_depth && supers > 0 {
            push(rest, offset);
        }
    }
    found
}

/// (file, line, module, imported) for every import a module may not make.
fn violations(src: &Path) -> Vec<String> {
    let known: BTreeSet<&str> = ALLOWED.iter().map(|(m, _)| *m).collect();
    let mut files = Vec::new();
    rust_files(src, &mut files);
    files.sort();
    let mut bad = Vec::new();
    for file in files {
        let relative = file.strip_prefix(src).expect("under src/");
        let parts: Vec<String> = relative
            .iter()
            .map(|p| p.to_string_lossy().into_owned())
            .collect();
        let top = parts[0].trim_end_matches(".rs").to_string();
        if top == "lib" || top == "main" || top == "cli" {
            continue;
        }
        let Some((_, allowed)) = ALLOWED.iter().find(|(m, _)| *m == top) else {
            bad.push(format!(
                "{}: module `{top}` is not in tests/geometry/layers.rs' ALLOWED table",
                relative.display()
            ));
            continue;
        };
        let depth = if parts.last().is_some_and(|p| p == "mod.rs") {
            parts.len() - 1
        } else {
            parts.len()
        };
        let source = std::fs::read_to_string(&file).expect("readable source");
        for (module, line) in imported_modules(&strip_comments(&source), depth) {
            if module == top || !known.contains(module.as_str()) {
                // Its own items, or a root item that is not a module (none today).
                continue;
            }
            if !allowed.contains(&module.as_str()) {
                bad.push(format!(
                    "src/{}:{line}: `{top}` imports `{module}`, which is not below it",
                    relative.display()
                ));
            }
        }
    }
    bad
}

#[test]
fn no_layer_imports_a_higher_one() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let bad = violations(&src);
    assert!(
        bad.is_empty(),
        "layer violations (docs/architecture.md, \"Modules and who may import whom\"):\n{}",
        bad.join("\n")
    );
}

#[test]
fn every_library_module_is_in_the_table() {
    let lib = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs"))
        .expect("src/lib.rs");
    let code = strip_comments(&lib);
    for line in code.lines() {
        let line = line.trim();
        let Some(rest) = line
            .strip_prefix("pub mod ")
            .or_else(|| line.strip_prefix("mod "))
        else {
            continue;
        };
        let name = identifier_at(rest);
        assert!(
            ALLOWED.iter().any(|(m, _)| *m == name),
            "src/lib.rs declares `{name}`, which tests/geometry/layers.rs' ALLOWED table lacks"
        );
    }
}

/// The checker itself: the forms of path it must see, and a comment it must not.
#[test]
fn the_checker_sees_grouped_nested_and_super_paths() {
    let code = strip_comments(
        "use crate::{geometry::Foo, sim::{pose, unicycle}, Error};\n\
         // use crate::render::Nothing;\n\
         /* crate::pipeline */ let x = crate::vision::frontend::Backend::Cpu;\n\
         use super::super::gpu::GpuContext;\n\
         let s = \"a // not a comment\"; use crate::control::Controller;\n",
    );
    let found: Vec<String> = imported_modules(&code, 2)
        .into_iter()
        .map(|(m, _)| m)
        .collect();
    assert_eq!(
        found,
        ["geometry", "sim", "error", "vision", "control", "gpu"],
        "{code}"
    );
}
