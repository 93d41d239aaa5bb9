//! GPU pass timing with timestamp queries: each timed compute pass writes a timestamp at its
//! beginning and end.

use crate::error::{Error, Result};
use crate::gpu::GpuContext;

pub struct PassTimer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    capacity: u32,
    labels: Vec<&'static str>,
    period_ns: f64,
}

impl PassTimer {
    /// A timer for up to `passes` passes per submission; None without timestamp support.
    pub fn new(ctx: &GpuContext, passes: u32) -> Option<Self> {
        if !ctx.has_timestamps() {
            return None;
        }
        let capacity = passes * 2;
        let set = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("pass timer"),
            ty: wgpu::QueryType::Timestamp,
            count: capacity,
        });
        let resolve = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("pass timer resolve"),
            size: capacity as u64 * 8,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        Some(PassTimer {
            set,
            resolve,
            capacity,
            labels: Vec::new(),
            period_ns: ctx.queue.get_timestamp_period() as f64,
        })
    }

    /// Timestamp writes for the next pass, labelled `label`.
    pub fn next(&mut self, label: &'static str) -> wgpu::ComputePassTimestampWrites<'_> {
        let i = self.labels.len() as u32;
        assert!(2 * i + 1 < self.capacity, "pass timer holds {} passes", self.capacity / 2);
        self.labels.push(label);
        wgpu::ComputePassTimestampWrites {
            query_set: &self.set,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        }
    }

    pub fn resolve(&self, encoder: &mut wgpu::CommandEncoder) {
        let n = self.labels.len() as u32 * 2;
        if n > 0 {
            encoder.resolve_query_set(&self.set, 0..n, &self.resolve, 0);
        }
    }

    /// Seconds of every pass timed since the last call, in order; then starts over.
    pub fn read(&mut self, ctx: &GpuContext) -> Result<Vec<(&'static str, f64)>> {
        let n = self.labels.len();
        let ticks: Vec<u64> = ctx.read(&self.resolve, 0, 2 * n)?;
        let out = self
            .labels
            .drain(..)
            .enumerate()
            .map(|(i, label)| {
                let dt = ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * self.period_ns * 1e-9;
                (label, dt)
            })
            .collect();
        if ticks.iter().all(|&t| t == 0) && n > 0 {
            return Err(Error::Gpu("timestamp queries returned nothing".into()));
        }
        Ok(out)
    }
}
