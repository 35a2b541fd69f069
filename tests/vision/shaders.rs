//! Every WGSL file in shaders/ parses and validates with naga, without a GPU.

use std::path::Path;

#[test]
fn every_shader_validates_with_naga() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut checked = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("shaders/ exists") {
        let path = entry.expect("readable entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
            continue;
        }
        let body = std::fs::read_to_string(&path).expect("readable shader");
        // Stages are loaded with the shared structs prepended (`wgsl_with_common!`); the
        // prelude itself must validate alone too.
        let source = if path.file_name() == Some(std::ffi::OsStr::new("common.wgsl")) {
            body
        } else {
            format!("{}{body}", include_str!("../../shaders/common.wgsl"))
        };
        let module = naga::front::wgsl::parse_str(&source)
            .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&source)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&source)));
        assert!(
            module
                .entry_points
                .iter()
                .all(|e| e.stage == naga::ShaderStage::Compute),
            "{}: only compute entry points are expected",
            path.display()
        );
        checked.push(path);
    }
    assert!(!checked.is_empty(), "no shaders found in {}", dir.display());
}
