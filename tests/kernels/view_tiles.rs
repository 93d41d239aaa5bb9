use wgnerf::cpu;
use wgnerf::kernels::march::DROPPED;
use wgnerf::kernels::view_tiles::{CursorGpu, Format, Show, ViewTiles, ViewTilesBuffers, ViewTilesGpu};
use wgnerf::kernels::BatchGpu;
use wgnerf_tests::{ctx, rng, run};

const POISON: u32 = 0xffff_ffff;

#[test]
fn view_tiles_match_reference() {
    let ctx = ctx();
    let mut r = rng("view_tiles");
    let kernel = ViewTiles::new(ctx).unwrap();
    let mut stored = 0;
    let below = |r: &mut wgnerf::rng::SplitMix64, n: u32| (r.next_u64() % n as u64) as u32;
    for case in 0..24 {
        let format = [Format::Rgba8, Format::Bgra8, Format::Rgba32Float][case % 3];
        let (width, height) = (1 + below(&mut r, 40), 1 + below(&mut r, 12));
        // A band of the view's rows: all of them, or some.
        let row0 = if case % 2 == 0 { 0 } else { below(&mut r, height) };
        let rows = 1 + below(&mut r, height - row0);
        let end = (row0 + rows) * width;
        let rays_per_pixel = [1, 4][case / 3 % 2];
        let tile_pixels = 1 + below(&mut r, 150);
        // Rows padded as a texture copy pads them, and sometimes more.
        let row_words = (width * format.words()).next_multiple_of(64) + below(&mut r, 3) * 64;
        // Every display: the depth range anywhere.
        let near = r.range(0.5, 3.0) as f32;
        let show = [Show::Colour, Show::Depth { near, far: near + r.range(0.5, 4.0) as f32 }, Show::Opacity]
            [case / 4 % 3];
        let (show, near, far) = show.code();
        let prm = ViewTilesGpu {
            end,
            tile_pixels,
            rays_per_pixel,
            samples_per_ray: [0, 7][case / 6 % 2],
            width,
            row_words,
            format: format as u32,
            row0,
            show,
            near,
            far,
            _pad: 0,
        };
        // The cursor anywhere in the band, at its end included (a round after the last tile).
        let start = match case % 4 {
            0 => end,
            _ => row0 * width + below(&mut r, rows * width),
        };
        let cursor0 = CursorGpu { next: start, first: POISON, n_pixels: POISON, _pad: 0 };
        let tile_rays = (tile_pixels * rays_per_pixel) as usize;
        // The march keeps a prefix of the rays: cut anywhere, the first ray and none included.
        let cut = match case % 5 {
            0 => 0,
            1 => tile_rays,
            _ => below(&mut r, tile_rays as u32 + 1) as usize,
        };
        let ranges: Vec<[u32; 2]> = (0..tile_rays)
            .map(|i| if i < cut { [below(&mut r, 1000), below(&mut r, 50)] } else { [DROPPED, 0] })
            .collect();
        // Outside [0, 1] too: 8-bit texels clamp.
        let mut color: Vec<[f32; 4]> =
            (0..tile_pixels).map(|_| [0; 4].map(|_| r.range(-0.2, 1.2) as f32)).collect();
        // Some rays hit nothing.
        for c in color.iter_mut().step_by(5) {
            c[3] = r.range(0.0, 1e-3) as f32;
        }
        // Depth sums: opacity times a depth around the range (outside it too).
        let depth: Vec<f32> = color.iter().map(|c| c[3] * r.range(0.0, 8.0) as f32).collect();
        let params = ctx.uniform_init("view tiles", &prm);
        let cursor = ctx.storage_init("cursor", &[cursor0]);
        let batch = ctx.storage_init("batch", &[BatchGpu { n_rays: POISON, ..Default::default() }]);
        let ranges_buf = ctx.storage_init("ranges", &ranges);
        let color_buf = ctx.storage_init("color", &color);
        let depth_buf = ctx.storage_init("depth", &depth);
        let image = ctx.storage("image", (row_words * rows) as u64 * 4);
        ctx.poison(&image);
        let bind = kernel.bind(
            ctx,
            &ViewTilesBuffers {
                params: &params,
                cursor: &cursor,
                batch: &batch,
                ray_ranges: &ranges_buf,
                color: &color_buf,
                image: &image,
                depth: &depth_buf,
            },
        );
        run(|pass| {
            kernel.record_next(pass, &bind);
            kernel.record_store(pass, &bind, tile_pixels);
        });
        let mut want_cursor = cursor0;
        let want_batch = cpu::view_tiles::next(&prm, &mut want_cursor);
        let mut want_image = vec![POISON; (row_words * rows) as usize];
        let n = want_cursor.n_pixels as usize;
        cpu::view_tiles::store(&prm, &mut want_cursor, &ranges, &color[..n], &depth[..n], &mut want_image);
        let got_batch: Vec<BatchGpu> = ctx.read_all(&batch).unwrap();
        let got_cursor: Vec<CursorGpu> = ctx.read_all(&cursor).unwrap();
        let got_image: Vec<u32> = ctx.read_all(&image).unwrap();
        assert_eq!(got_batch[0], want_batch, "case {case}: batch");
        assert_eq!(got_cursor[0], want_cursor, "case {case}: cursor");
        for (i, (&g, &w)) in got_image.iter().zip(&want_image).enumerate() {
            let close = match format {
                // The turbo polynomial is evaluated in f32 here, f64 there.
                Format::Rgba32Float => {
                    let (g, w) = (f32::from_bits(g), f32::from_bits(w));
                    !g.is_nan() && (g - w).abs() <= 1e-5 * w.abs().max(1.0)
                }
                // A product rounded to the nearest byte may land one off where it is a half.
                _ => {
                    (g == POISON) == (w == POISON)
                        && g.to_le_bytes().iter().zip(w.to_le_bytes()).all(|(&a, b)| a.abs_diff(b) <= 1)
                }
            };
            assert!(close || (g == POISON && w == POISON), "case {case}: word {i}: {g:#x}, want {w:#x}");
        }
        stored += (want_cursor.next != start) as u32;
    }
    assert!(stored >= 8, "only {stored} of 24 cases stored a pixel");
}
