//! Memory predicted before it is allocated: render sizes against a pixel limit and the host's
//! available memory, a trainer's buffers against the adapter's limits, so that an impossible
//! size is refused with the number it would need instead of hanging or aborting mid-way.

use crate::error::{Error, Result};
use crate::gpu::GpuContext;

/// The most pixels one rendered view may have (16384 x 16384).
pub const MAX_RENDER_PIXELS: u64 = 1 << 28;

/// Host bytes per rendered pixel: RGB, opacity and depth as f32.
pub const RENDER_BYTES_PER_PIXEL: u64 = 5 * 4;

/// The host's available memory (`MemAvailable` of /proc/meminfo), where known.
pub fn host_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// Refuses a `width` x `height` view whose output buffers would exceed
/// [`MAX_RENDER_PIXELS`] or `available` host bytes.
pub fn check_render_size(width: u32, height: u32, available: Option<u64>) -> Result<()> {
    let pixels = width as u64 * height as u64;
    let bytes = pixels.saturating_mul(RENDER_BYTES_PER_PIXEL);
    let refuse = |limit: String| {
        Err(Error::config(format!(
            "a {width}x{height} view: {pixels} pixels need {bytes} bytes of host memory for \
             the view's colour, opacity and depth, over {limit}"
        )))
    };
    if pixels > MAX_RENDER_PIXELS {
        return refuse(format!("the limit of {MAX_RENDER_PIXELS} pixels"));
    }
    match available {
        Some(a) if bytes > a => refuse(format!("the {a} bytes of memory available")),
        _ => Ok(()),
    }
}

/// What a trainer's buffers may use: the adapter's buffer limits and the host's memory.
#[derive(Clone, Debug)]
pub struct Budget {
    pub adapter: String,
    pub max_buffer_size: u64,
    pub max_binding: u64,
    /// Host bytes available (None: unknown, not checked).
    pub host_available: Option<u64>,
}

impl Budget {
    pub fn of(ctx: &GpuContext) -> Budget {
        Budget {
            adapter: ctx.adapter.name.clone(),
            max_buffer_size: ctx.limits.max_buffer_size,
            max_binding: ctx.limits.max_storage_buffer_binding_size,
            host_available: host_available(),
        }
    }

    /// Refuses `buffers` (label, bytes; each bound whole as one storage binding) plus
    /// `image_bytes` of textures when a buffer exceeds the adapter's limits, or their sum the
    /// host's available memory (GPU memory size is not exposed; on an integrated GPU or
    /// lavapipe it is host memory).
    pub fn check(&self, what: &str, buffers: &[(&str, u64)], image_bytes: u64) -> Result<()> {
        let limit = self.max_binding.min(self.max_buffer_size);
        if let Some((label, bytes)) = buffers.iter().find(|b| b.1 > limit) {
            return Err(Error::Unsupported {
                adapter: self.adapter.clone(),
                reason: format!(
                    "{what}: the {label} buffer would need {bytes} bytes, over its buffer limit of {limit} bytes"
                ),
            });
        }
        let total = buffers.iter().map(|b| b.1).fold(image_bytes, u64::saturating_add);
        match self.host_available {
            Some(a) if total > a => Err(Error::config(format!(
                "{what} would need {total} bytes of buffers and images, over the {a} bytes of memory available"
            ))),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn render_sizes_beyond_the_limits_are_refused_with_the_bytes() {
        assert!(check_render_size(800, 800, None).is_ok());
        assert!(check_render_size(16384, 16384, None).is_ok());
        let e = check_render_size(65536, 65536, None).unwrap_err().to_string();
        assert!(e.contains("a 65536x65536 view") && e.contains("85899345920 bytes"), "{e}");
        let e = check_render_size(100_000, 100_000, None).unwrap_err().to_string();
        assert!(e.contains("200000000000 bytes"), "{e}");
        let e = check_render_size(1000, 1000, Some(1_000_000)).unwrap_err().to_string();
        assert!(e.contains("20000000 bytes") && e.contains("1000000 bytes of memory available"), "{e}");
        assert!(!e.contains('\n'));
    }

    #[test]
    fn buffers_beyond_a_fake_budget_are_refused_with_the_bytes() {
        let budget = Budget {
            adapter: "fake".into(),
            max_buffer_size: 1 << 20,
            max_binding: 1 << 16,
            host_available: Some(1 << 18),
        };
        assert!(budget.check("training", &[("a", 1 << 16), ("b", 100)], 1000).is_ok());
        let e = budget.check("training", &[("a", 100), ("acts", 65537)], 0).unwrap_err().to_string();
        assert!(e.contains("acts buffer would need 65537 bytes") && e.contains("65536"), "{e}");
        let e = budget.check("training", &[("a", 1 << 16); 4], 1).unwrap_err().to_string();
        assert!(e.contains("262145 bytes") && e.contains("262144 bytes of memory"), "{e}");
        let unknown = Budget { host_available: None, ..budget };
        assert!(unknown.check("training", &[("a", 1 << 16); 64], u64::MAX).is_ok());
    }
}
