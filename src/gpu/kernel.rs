//! A compute kernel: one WGSL entry point compiled once, bound to buffers by position.

use super::GpuContext;
use crate::{Error, Result};

/// A compiled compute pipeline whose bind group 0 takes buffers at bindings 0, 1, 2, ...
#[derive(Debug)]
pub struct Kernel {
    /// The compiled pipeline, for `ComputePass::set_pipeline`.
    pub pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    label: &'static str,
}

impl Kernel {
    /// Compile `entry_point` of `source`. A shader the device rejects is an `Error::Gpu`.
    pub fn new(
        ctx: &GpuContext,
        label: &'static str,
        source: &str,
        entry_point: &str,
    ) -> Result<Self> {
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = ctx
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        let pipeline = ctx
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: None,
                module: &module,
                entry_point: Some(entry_point),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                cache: None,
            });
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("kernel {label}: {err}")));
        }
        let layout = pipeline.get_bind_group_layout(0);
        Ok(Self {
            pipeline,
            layout,
            label,
        })
    }

    /// A bind group with `buffers[i]` at binding `i`.
    pub fn bind(&self, ctx: &GpuContext, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(self.label),
            layout: &self.layout,
            entries: &entries,
        })
    }

    /// Record one dispatch of `workgroups` into `encoder`.
    pub fn dispatch(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        bind_group: &wgpu::BindGroup,
        workgroups: [u32; 3],
    ) {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(self.label),
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        pass.dispatch_workgroups(workgroups[0], workgroups[1], workgroups[2]);
    }
}

/// Workgroups needed to cover `n` items with `size` per group.
pub fn groups(n: u32, size: u32) -> u32 {
    n.div_ceil(size).max(1)
}

/// A 2-D grid of `n` workgroups (at most 65 535 along x, the guaranteed per-dimension limit);
/// kernels number them `wg.y · nwg.x + wg.x` and skip those at or past `n`.
pub fn flat_grid(n: u32) -> [u32; 3] {
    let x = n.clamp(1, 65535);
    [x, n.div_ceil(x).max(1), 1]
}
