//! Dynamic resolution: after the camera moves, one coarse frame at once (as coarse as the
//! frame-time target needs), then ever finer levels, each cut into bands of rows that fit a
//! few frames' time, until the view is at full resolution. Times come from the GPU's completions, so
//! the schedule follows the adapter: full resolution at once on a fast GPU, a few seconds of
//! refinement on lavapipe.

use std::ops::Range;

/// The coarsest level: a pixel of it covers this many pixels a side.
pub const MAX_DIVISOR: u32 = 16;
/// The first level's divisor before any band has been timed.
const FIRST_GUESS: u32 = 8;
/// Frames' time a refining band may take: the camera rests, and each frame's fixed costs
/// (the panels, the present, a band's set-up) would otherwise take most of it on a slow
/// adapter.
pub const REFINE_FRAMES: f64 = 3.0;
/// Pixels a refining band takes at least: a render tile's worth (`wgnerf::model::DEFAULT_TILE_RAYS`),
/// since a band shorter than a tile costs a tile's passes all the same.
pub const MIN_BAND_PIXELS: f64 = wgnerf::model::DEFAULT_TILE_RAYS as f64;

/// One resolution level of a view: the window's size divided by `divisor`, rounded up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Level {
    pub divisor: u32,
    pub width: u32,
    pub height: u32,
}

impl Level {
    fn of(divisor: u32, width: u32, height: u32) -> Level {
        Level { divisor, width: width.div_ceil(divisor), height: height.div_ceil(divisor) }
    }
}

/// Rows of a level to render next.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Band {
    pub level: Level,
    pub rows: Range<u32>,
    /// The view it belongs to (a count of restarts).
    pub view: u64,
}

/// Where the refinement of the current view stands.
#[derive(Clone, Debug)]
pub struct Refiner {
    /// Seconds a frame's band may take.
    pub target: f64,
    /// Pixels a second the adapter renders (a running mean of the bands timed).
    rate: Option<f64>,
    /// The level being built, its rows handed out and its rows done; `None`: the next band
    /// starts a new level (a new view where nothing is shown).
    building: Option<(Level, u32, u32)>,
    /// The finest level completed for the current view.
    shown: Option<Level>,
    size: (u32, u32),
    /// Restarts so far: the current view's number.
    view: u64,
}

impl Refiner {
    pub fn new(target: f64) -> Self {
        Refiner { target, rate: None, building: None, shown: None, size: (0, 0), view: 0 }
    }

    /// The camera or the window changed: the next band is a coarse frame of the new view.
    pub fn restart(&mut self) {
        self.view += 1;
        self.building = None;
        self.shown = None;
    }

    /// The pixels a second measured so far.
    pub fn rate(&self) -> Option<f64> {
        self.rate
    }

    /// The finest level completed for the current view.
    pub fn shown(&self) -> Option<Level> {
        self.shown
    }

    /// The level being built and its rows done.
    pub fn building(&self) -> Option<(Level, u32)> {
        self.building.map(|(l, _, done)| (l, done))
    }

    /// Whether the view is at full resolution.
    pub fn finished(&self) -> bool {
        self.shown.is_some_and(|l| l.divisor == 1)
    }

    /// What to render next for a view of `width` × `height`, or `None` when it is finished.
    pub fn next_band(&mut self, width: u32, height: u32) -> Option<Band> {
        if self.size != (width, height) {
            self.size = (width, height);
            self.restart();
        }
        if self.finished() {
            return None;
        }
        let budget = self.rate.map(|r| r * self.target);
        let (level, issued) = match (self.building, self.shown) {
            // Every row handed out: the next level waits for them.
            (Some((l, issued, _)), _) if issued >= l.height => return None,
            (Some((l, issued, _)), _) => (l, issued),
            // A new view: the level that fits one frame, whole.
            (None, None) => {
                let divisor = match budget {
                    None => FIRST_GUESS,
                    Some(px) => ((width as f64 * height as f64 / px.max(1.0)).sqrt().ceil() as u32)
                        .clamp(1, MAX_DIVISOR),
                };
                let level = Level::of(divisor, width, height);
                self.building = Some((level, level.height, 0));
                return Some(Band { level, rows: 0..level.height, view: self.view });
            }
            (None, Some(shown)) => (Level::of(shown.divisor / 2, width, height), 0),
        };
        let rows = match budget {
            None => level.height - issued,
            Some(px) => {
                let px = (px * REFINE_FRAMES).max(MIN_BAND_PIXELS);
                ((px / level.width as f64) as u32).clamp(1, level.height - issued)
            }
        };
        let done = self.building.map_or(0, |b| b.2);
        self.building = Some((level, issued + rows, done));
        Some(Band { level, rows: issued..issued + rows, view: self.view })
    }

    /// `band` finished on the GPU after `seconds`.
    pub fn done(&mut self, band: &Band, seconds: f64) {
        let pixels = (band.rows.end - band.rows.start) as f64 * band.level.width as f64;
        if seconds > 0.0 {
            let rate = pixels / seconds;
            self.rate = Some(self.rate.map_or(rate, |r| 0.7 * r + 0.3 * rate));
        }
        // A band of a view since replaced counts for the rate only.
        let Some((level, issued, done)) =
            self.building.filter(|b| band.view == self.view && b.0 == band.level)
        else {
            return;
        };
        // Bands finish in the order they were handed out.
        let done = done.max(band.rows.end);
        if done >= level.height {
            self.shown = Some(level);
            self.building = None;
        } else {
            self.building = Some((level, issued, done));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs the refinement of a `w` × `h` view on an adapter of `rate` pixels a second.
    fn refine(r: &mut Refiner, w: u32, h: u32, rate: f64) -> Vec<Band> {
        let mut bands = Vec::new();
        while let Some(b) = r.next_band(w, h) {
            let px = (b.rows.end - b.rows.start) as f64 * b.level.width as f64;
            r.done(&b, px / rate);
            bands.push(b);
            assert!(bands.len() < 100_000, "never finishes");
        }
        bands
    }

    #[test]
    fn levels_halve_to_full_resolution_in_bands_that_cover_them() {
        let mut r = Refiner::new(1.0 / 30.0);
        let bands = refine(&mut r, 800, 600, 16_000.0);
        assert_eq!(bands[0].level.divisor, FIRST_GUESS, "untimed: the first guess");
        assert!(r.finished());
        let mut divisors: Vec<u32> = bands.iter().map(|b| b.level.divisor).collect();
        divisors.dedup();
        assert_eq!(divisors, [8, 4, 2, 1]);
        for d in divisors {
            let rows: Vec<&Range<u32>> =
                bands.iter().filter(|b| b.level.divisor == d).map(|b| &b.rows).collect();
            assert_eq!(rows[0].start, 0);
            assert!(rows.windows(2).all(|w| w[0].end == w[1].start), "bands follow each other");
            assert_eq!(rows.last().unwrap().end, 600u32.div_ceil(d));
        }
        // Once timed, a band fits the target (or is a single row).
        let last = bands.last().unwrap();
        let px = (last.rows.end - last.rows.start) * last.level.width;
        let budget = (16_000.0 / 30.0 * REFINE_FRAMES).max(MIN_BAND_PIXELS);
        assert!(px as f64 <= budget * 1.01 || last.rows.len() == 1);
    }

    #[test]
    fn a_new_view_starts_as_coarse_as_the_rate_needs() {
        let mut r = Refiner::new(1.0 / 30.0);
        refine(&mut r, 800, 800, 16_000.0);
        r.restart();
        let b = r.next_band(800, 800).unwrap();
        // 640k pixels at 16k a second in 1/30 s: 1/16 per side at most.
        assert_eq!(b.level.divisor, MAX_DIVISOR);
        assert_eq!(b.rows, 0..50);
        // A fast adapter: full resolution at once.
        let mut fast = Refiner::new(1.0 / 30.0);
        refine(&mut fast, 800, 800, 1e9);
        fast.restart();
        assert_eq!(fast.next_band(800, 800).unwrap().level.divisor, 1);
        // A resize restarts.
        refine(&mut fast, 800, 800, 1e9);
        assert!(fast.next_band(800, 800).is_none());
        assert!(fast.next_band(640, 480).is_some());
    }

    #[test]
    fn bands_can_be_handed_out_before_the_last_is_done() {
        let mut r = Refiner::new(1.0 / 30.0);
        let seconds = |b: &Band| (b.rows.end - b.rows.start) as f64 * b.level.width as f64 / 16_000.0;
        refine(&mut r, 800, 800, 16_000.0);
        r.restart();
        let coarse = r.next_band(800, 800).unwrap();
        assert!(r.next_band(800, 800).is_none(), "the next level waits for the coarse frame");
        r.done(&coarse, seconds(&coarse));
        let (a, b) = (r.next_band(800, 800).unwrap(), r.next_band(800, 800).unwrap());
        assert_eq!((a.level, a.rows.end), (b.level, b.rows.start), "the second band follows the first");
        r.done(&a, seconds(&a));
        assert_eq!(r.building(), Some((a.level, a.rows.end)));
        r.done(&b, seconds(&b));
        assert_eq!(r.building().map(|b| b.1), Some(b.rows.end));
    }

    #[test]
    fn a_stale_band_counts_for_the_rate_only() {
        let mut r = Refiner::new(0.1);
        let b = r.next_band(100, 100).unwrap();
        r.restart();
        let fresh = r.next_band(100, 100).unwrap();
        r.done(&b, 0.5);
        assert!(r.rate().is_some() && r.shown().is_none(), "the stale band completed nothing");
        r.done(&fresh, 0.5);
        assert_eq!(r.shown(), Some(fresh.level));
    }
}
