use wgnerf::cpu;
use wgnerf::gpu::UniformSlots;
use wgnerf::kernels::composite::{Composite, CompositeBuffers};
use wgnerf::kernels::ChunkGpu;
use wgnerf_tests::{as_f32, assert_close, ctx, flat4, rng, run};

use super::{random_rays, rays_gpu};

/// Densities from empty space to opaque (some exactly zero), colours in (0, 1).
fn random_field(r: &mut wgnerf::rng::SplitMix64, n: usize) -> Vec<[f64; 4]> {
    (0..n)
        .map(|_| {
            let sigma = match r.next_u64() % 4 {
                0 => 0.0,
                1 => r.range(0.01, 0.5),
                2 => r.range(0.5, 5.0),
                _ => r.range(5.0, 60.0),
            };
            [sigma, r.next_f64(), r.next_f64(), r.next_f64()].map(|v| v as f32 as f64)
        })
        .collect()
}

#[test]
fn compositing_matches_reference_and_finite_differences() {
    let ctx = ctx();
    let mut r = rng("composite");
    let (n_rays, n_samples) = (90usize, 24usize);
    let rays = random_rays(&mut r, n_rays, n_samples);
    let field = random_field(&mut r, n_rays * n_samples);
    let background = 1.0;
    let d_color: Vec<[f64; 3]> =
        (0..n_rays).map(|_| [0; 3].map(|_| r.range(-1.0, 1.0) as f32 as f64)).collect();

    let chunks = UniformSlots::new(
        ctx,
        "chunks",
        &[ChunkGpu {
            ray_offset: 0,
            n_rays: n_rays as u32,
            n_samples: (n_rays * n_samples) as u32,
            index: 0,
        }],
    );
    let f_buf = ctx.storage_init("field", &as_f32(&flat4(&field)));
    let ts = ctx.storage_init("ts", &as_f32(&rays.ts));
    let rays_buf = ctx.storage_init("rays", &rays_gpu(&rays));
    let color = ctx.storage("color", n_rays as u64 * 16);
    let depth = ctx.storage("depth", n_rays as u64 * 4);
    let dc: Vec<f32> = d_color.iter().flat_map(|g| [g[0] as f32, g[1] as f32, g[2] as f32, 0.0]).collect();
    let dc_buf = ctx.storage_init("d_color", &dc);
    let d_field = ctx.storage("d_field", (n_rays * n_samples) as u64 * 16);
    let (want_c, want_d) = cpu::composite::forward(&rays, &field, background);
    let kernel = Composite::new(ctx, n_samples as u32, background as f32).unwrap();
    let bind = kernel.bind(
        ctx,
        &CompositeBuffers {
            chunks: &chunks,
            field: &f_buf,
            ts: &ts,
            rays: &rays_buf,
            color: &color,
            depth: &depth,
            d_color: &dc_buf,
            d_field: &d_field,
        },
    );
    ctx.poison(&color);
    ctx.poison(&depth);
    ctx.poison(&d_field);
    run(|pass| kernel.forward(pass, &bind, 0, n_rays as u32));
    assert_close("color", &ctx.read_all::<f32>(&color).unwrap(), &flat4(&want_c), 1e-4, 1e-3);
    assert_close("depth", &ctx.read_all::<f32>(&depth).unwrap(), &want_d, 1e-4, 1e-3);

    run(|pass| kernel.backward(pass, &bind, 0, n_rays as u32));
    let got = ctx.read_all::<f32>(&d_field).unwrap();
    let want = cpu::composite::backward(&rays, &field, &want_c, &d_color, background);
    assert_close("d_field", &got, &flat4(&want), 1e-4, 1e-2);

    // Finite differences of L = sum_r g_r . C_r on the reference forward.
    let loss = |f: &[[f64; 4]]| -> f64 {
        let (c, _) = cpu::composite::forward(&rays, f, background);
        c.iter().zip(&d_color).map(|(c, g)| (0..3).map(|k| c[k] * g[k]).sum::<f64>()).sum()
    };
    let scale = got.iter().map(|v| v.abs() as f64).fold(0.0, f64::max);
    let mut checked = 0;
    for i in (0..field.len()).step_by(7) {
        // Skip sample points where a density step would cross zero (not differentiable there).
        if field[i][0] < 0.01 {
            continue;
        }
        for c in 0..4 {
            let h = if c == 0 { 1e-6 * field[i][0].max(1.0) } else { 1e-6 };
            let mut fp = field.clone();
            let mut fm = field.clone();
            fp[i][c] += h;
            fm[i][c] -= h;
            let fd = (loss(&fp) - loss(&fm)) / (2.0 * h);
            let g = got[i * 4 + c] as f64;
            assert!(
                (fd - g).abs() <= 2e-3 * (fd.abs() + 1e-3 * scale),
                "sample {i} channel {c}: backward {g} vs finite difference {fd}"
            );
            checked += 1;
        }
    }
    assert!(checked > 100, "only {checked} finite-difference checks ran");
}
