//! `episervo info`: which adapter would run the kernels, and its limits.

use episervo::gpu::{AdapterRequest, GpuContext};
use episervo::Result;

use super::output::Output;

#[derive(clap::Args)]
pub struct InfoArgs {
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: InfoArgs, out: &mut Output) -> Result<()> {
    let ctx = GpuContext::new(&AdapterRequest::default())?;
    let summary = ctx.summary();
    if args.json {
        out.line(format_args!(
            "{}",
            serde_json::to_string_pretty(&summary)
                .map_err(|e| episervo::Error::Gpu(e.to_string()))?
        ));
    } else {
        out.line(format_args!("adapter:     {}", summary.name));
        out.line(format_args!("backend:     {}", summary.backend));
        out.line(format_args!(
            "device type: {}{}",
            summary.device_type,
            if summary.software { " (software)" } else { "" }
        ));
        out.line(format_args!(
            "driver:      {} {}",
            summary.driver, summary.driver_info
        ));
        let l = &summary.limits;
        out.line(format_args!(
            "max storage buffer binding: {} bytes",
            l.max_storage_buffer_binding_size
        ));
        out.line(format_args!(
            "max buffer size:            {} bytes",
            l.max_buffer_size
        ));
        out.line(format_args!(
            "storage buffers per stage:  {}",
            l.max_storage_buffers_per_shader_stage
        ));
        out.line(format_args!(
            "max workgroup size x:       {}",
            l.max_compute_workgroup_size_x
        ));
        out.line(format_args!(
            "max invocations/workgroup:  {}",
            l.max_compute_invocations_per_workgroup
        ));
        out.line(format_args!(
            "max workgroups/dimension:   {}",
            l.max_compute_workgroups_per_dimension
        ));
        out.line(format_args!(
            "workgroup storage:          {} bytes",
            l.max_compute_workgroup_storage_size
        ));
    }
    Ok(())
}
