//! The window: winit's event loop, a wgpu surface on wgnerf's device, egui's panels over the
//! view, and the frame loop that hands the GPU one band of the view at a time.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use wgnerf::dataset::Aabb;
use wgnerf::glam::DVec3;
use wgnerf::{wgpu, Error, GpuContext, Model, RenderOptions, Result};
use winit::application::ApplicationHandler;
use winit::event::WindowEvent;
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::window::{Window, WindowId};

use super::controls::Controls;
use super::path::CameraPath;
use super::refine::{Band, Level, Refiner};
use super::script::{Action, Input, Shown, Step};
use super::{Scene, ViewArgs};

/// The view's texels: egui samples them as gamma-space colour, which they are (the image
/// values training fitted).
const VIEW_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// Frames a second of a saved camera path.
const PATH_FPS: f64 = 24.0;

/// What a window opens on.
pub enum Start {
    /// A trained checkpoint and the scene around it.
    Checkpoint(Box<(Scene, wgnerf::Checkpoint)>),
    /// A run that trains as the window watches (`train --view`).
    Live(Box<super::live::Launch>),
}

/// Runs the window until it closes; a live run's training thread is handed back, still going.
pub fn run(args: ViewArgs, start: Start, script: Vec<Step>) -> Result<Option<super::live::Training>> {
    let event_loop =
        EventLoop::new().map_err(|e| Error::config(format!("view cannot open a window: {e}")))?;
    event_loop.set_control_flow(ControlFlow::Poll);
    let mut app = App { args, start: Some(start), script, viewer: None, training: None, result: Ok(()) };
    event_loop.run_app(&mut app).map_err(|e| Error::config(format!("view's event loop failed: {e}")))?;
    // The viewer (and its hold on the live link) goes before training is waited for.
    app.viewer = None;
    app.result.map(|()| app.training)
}

struct App {
    args: ViewArgs,
    start: Option<Start>,
    script: Vec<Step>,
    viewer: Option<Viewer>,
    training: Option<super::live::Training>,
    result: Result<()>,
}

impl App {
    fn open(&mut self, event_loop: &ActiveEventLoop, start: Start) -> Result<Viewer> {
        let display = Display::open(event_loop, &self.args)?;
        let (scene, source) = match start {
            Start::Checkpoint(b) => {
                let (scene, ck) = *b;
                let model = Model::from_checkpoint(display.ctx.clone(), &ck, RenderOptions::default())?;
                (scene, Source::Model(model))
            }
            Start::Live(launch) => {
                let (scene, link, training) = launch.start(display.ctx.clone())?;
                self.training = Some(training);
                (scene, Source::Live(link))
            }
        };
        Viewer::new(display, &self.args, scene, source, std::mem::take(&mut self.script))
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        let Some(start) = self.start.take() else { return };
        match self.open(event_loop, start) {
            Ok(v) => self.viewer = Some(v),
            Err(e) => {
                self.result = Err(e);
                event_loop.exit();
            }
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _: WindowId, event: WindowEvent) {
        let Some(v) = self.viewer.as_mut() else { return };
        let response = v.egui.on_window_event(&v.window, &event);
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(size) => v.resize(size.width, size.height),
            WindowEvent::RedrawRequested => match v.frame() {
                Ok(true) => v.window.request_redraw(),
                Ok(false) => event_loop.exit(),
                Err(e) => {
                    self.result = Err(e);
                    event_loop.exit();
                }
            },
            _ => {
                if response.repaint {
                    v.window.request_redraw();
                }
            }
        }
    }

    fn about_to_wait(&mut self, _: &ActiveEventLoop) {
        if let Some(v) = &self.viewer {
            v.window.request_redraw();
        }
    }
}

/// The window, its surface and the device both draw with.
struct Display {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    ctx: Arc<GpuContext>,
}

impl Display {
    fn open(event_loop: &ActiveEventLoop, args: &ViewArgs) -> Result<Self> {
        let (w, h) = args.size;
        let attributes = Window::default_attributes()
            .with_title("wgnerf view")
            .with_inner_size(winit::dpi::PhysicalSize::new(w, h));
        let window = Arc::new(
            event_loop
                .create_window(attributes)
                .map_err(|e| Error::config(format!("view cannot open a window: {e}")))?,
        );
        let instance = wgnerf::gpu::instance(args.gpu.backend);
        let surface = instance
            .create_surface(window.clone())
            .map_err(|e| Error::config(format!("view cannot draw into its window: {e}")))?;
        let (mut ctx, caps) = GpuContext::open_for_surface(&instance, &surface, args.gpu.adapter.as_deref())?;
        if let Some(on) = args.gpu.uniforms_as_storage {
            ctx.uniforms_as_storage = on;
        }
        ctx.mlp_lanes = args.gpu.mlp.as_deref().map(|m| m == "lanes");
        eprintln!("adapter: {}", ctx.adapter);
        let ctx = Arc::new(ctx);
        // Gamma-space formats first (egui's preference), else whatever the surface offers.
        let format = [wgpu::TextureFormat::Bgra8Unorm, wgpu::TextureFormat::Rgba8Unorm]
            .into_iter()
            .find(|f| caps.formats.contains(f))
            .or_else(|| caps.formats.first().copied())
            .ok_or_else(|| Error::config("the window's surface offers no texture format"))?;
        let present_mode = [wgpu::PresentMode::Mailbox, wgpu::PresentMode::Fifo]
            .into_iter()
            .find(|m| caps.present_modes.contains(m))
            .unwrap_or(wgpu::PresentMode::Fifo);
        let size = window.inner_size();
        let config = wgpu::SurfaceConfiguration {
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            format,
            color_space: Default::default(),
            width: size.width.max(1),
            height: size.height.max(1),
            present_mode,
            desired_maximum_frame_latency: 2,
            alpha_mode: caps.alpha_modes.first().copied().unwrap_or(wgpu::CompositeAlphaMode::Auto),
            view_formats: vec![],
        };
        surface.configure(&ctx.device, &config);
        Ok(Display { window, surface, config, ctx })
    }
}

/// What the views render from: a loaded model, or a run training on another thread.
enum Source {
    Model(Model),
    Live(super::live::Link),
}

/// A level's texture, registered with egui.
struct LevelTexture {
    level: Level,
    texture: wgpu::Texture,
    id: egui::TextureId,
}

/// A picture of the window to save once the view is at full resolution.
struct Shot {
    file: PathBuf,
    /// Close the viewer after it (`--screenshot`).
    exit: bool,
    /// With the panels, or the view alone.
    panels: bool,
}

/// A band submitted to the GPU, not yet known to be done.
struct InFlight {
    band: Band,
    submitted: Instant,
    done: Arc<AtomicBool>,
}

struct Viewer {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    ctx: Arc<GpuContext>,
    source: Source,
    egui: egui_winit::State,
    painter: egui_wgpu::Renderer,
    scene: Scene,
    controls: Controls,
    refiner: Refiner,
    shown: Option<LevelTexture>,
    building: Option<LevelTexture>,
    /// Bands on the GPU, oldest first: two, so that it never waits for the next.
    in_flight: std::collections::VecDeque<InFlight>,
    /// When the last band was seen done (a band's time starts there or at its submission).
    last_done: Instant,
    path: CameraPath,
    /// Seconds into the path the preview shows, while it plays.
    preview: Option<f64>,
    /// The dataset camera last stepped to.
    camera_index: usize,
    script: Vec<Step>,
    started: Option<Instant>,
    last_frame: Instant,
    frame_seconds: f64,
    /// Where to save the window's pixels once the view is at full resolution, and whether to
    /// exit then.
    screenshot: Option<Shot>,
    show_panels: bool,
    /// What the view shows: colour, depth or opacity.
    display: Shown,
    /// The crop box the panel edits (`None` for a seed model: no scene box), and whether it
    /// applies.
    crop_box: Option<Aabb>,
    crop_on: bool,
    /// Print each level's render time (`--timings`), from its first band's submission.
    timings: Option<Option<Instant>>,
    status: String,
    quit: bool,
}

impl Viewer {
    fn new(
        display: Display,
        args: &ViewArgs,
        scene: Scene,
        source: Source,
        script: Vec<Step>,
    ) -> Result<Self> {
        let Display { window, surface, config, ctx } = display;
        let format = config.format;
        let egui_ctx = egui::Context::default();
        let max_side = ctx.limits.max_texture_dimension_2d as usize;
        let egui = egui_winit::State::new(
            egui_ctx,
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            Some(max_side),
        );
        // No dithering: a screenshot is the view's texels.
        let options = egui_wgpu::RendererOptions { dithering: false, ..Default::default() };
        let painter = egui_wgpu::Renderer::new(&ctx.device, format, options);
        let controls = Controls::from_camera(&scene.start, scene.centre, scene.up);
        let screenshot = args.screenshot.clone().map(|file| Shot { file, exit: true, panels: false });
        let crop_box = args.crop.or(scene.cube);
        Ok(Viewer {
            show_panels: screenshot.is_none(),
            display: Shown::Colour,
            crop_on: args.crop.is_some(),
            crop_box,
            timings: args.timings.then_some(None),
            window,
            surface,
            config,
            ctx,
            source,
            egui,
            painter,
            scene,
            controls,
            refiner: Refiner::new(args.frame_ms / 1000.0),
            shown: None,
            building: None,
            in_flight: Default::default(),
            last_done: Instant::now(),
            path: CameraPath::default(),
            preview: None,
            camera_index: 0,
            script,
            started: None,
            last_frame: Instant::now(),
            frame_seconds: 0.0,
            screenshot,
            status: String::new(),
            quit: false,
        })
    }

    fn resize(&mut self, width: u32, height: u32) {
        if width > 0 && height > 0 {
            self.config.width = width;
            self.config.height = height;
            self.surface.configure(&self.ctx.device, &self.config);
            self.refiner.restart();
        }
    }

    /// The view's size in pixels: the window's.
    fn view_size(&self) -> (u32, u32) {
        (self.config.width, self.config.height)
    }

    /// The camera the view shows now, at `width` × `height`.
    fn camera(&self, width: u32, height: u32) -> wgnerf::Camera {
        let (w, h) = self.view_size();
        let full = match self.preview.and_then(|t| self.path.camera_at(t, w, h)) {
            Some(c) => c,
            None => self.controls.camera(w, h),
        };
        if (width, height) == (w, h) {
            full
        } else {
            full.resized(width, height)
        }
    }

    /// One frame: input, panels, the next band of the view, and the window's pixels. Returns
    /// false when the viewer should close.
    fn frame(&mut self) -> Result<bool> {
        let now = Instant::now();
        self.frame_seconds = (now - self.last_frame).as_secs_f64();
        self.last_frame = now;
        let started = *self.started.get_or_insert(now);
        let mut raw = self.egui.take_egui_input(&self.window);
        let elapsed = (now - started).as_secs_f64();
        let mut actions = Vec::new();
        // One step a frame at most: a slow frame does not merge a press, its moves and its
        // release into one, which would drag nothing.
        if self.script.first().is_some_and(|s| s.t <= elapsed) {
            match self.script.remove(0).input {
                Input::Event(e) => raw.events.push(e),
                Input::Action(a) => actions.push(a),
            }
        }
        self.collect_band()?;
        let egui_ctx = self.egui.egui_ctx().clone();
        let before = self.controls.clone();
        let preview_before = self.preview;
        let output = egui_ctx.run_ui(raw, |ui| {
            self.steer(ui.ctx());
            // Hidden while a screenshot waits: it is the view's pixels.
            if self.show_panels && self.screenshot.as_ref().is_none_or(|s| s.panels) {
                self.panels(ui, &mut actions);
            }
            self.paint_view(ui.ctx());
        });
        for a in actions {
            self.act(a)?;
        }
        if let Some(t) = self.preview.as_mut() {
            *t += self.frame_seconds;
            if *t > self.path.duration() {
                self.preview = None;
            }
        }
        if self.controls != before || self.preview != preview_before {
            self.refiner.restart();
        } else if let Source::Live(link) = &mut self.source {
            // A resting view of a run in training is drawn again as the model changes, at a
            // pace that leaves the GPU to training most of the time.
            if link.redraw_due(self.refiner.finished()) {
                self.refiner.restart();
            }
        }
        self.submit_band()?;
        self.egui.handle_platform_output(&self.window, output.platform_output.clone());
        self.draw(&egui_ctx, output)?;
        // A quit waits for the screenshot asked before it.
        Ok(!(self.quit && self.screenshot.is_none()))
    }

    /// Camera moves from the pointer, wheel and keys that the panels did not take.
    fn steer(&mut self, ctx: &egui::Context) {
        let dt = self.frame_seconds.min(0.1);
        let over_panels = ctx.egui_wants_pointer_input();
        let typing = ctx.egui_wants_keyboard_input();
        let ppp = ctx.pixels_per_point() as f64;
        let height = self.view_size().1;
        ctx.input(|i| {
            let d = i.pointer.delta();
            let (dx, dy) = (d.x as f64, d.y as f64);
            if !over_panels && (dx != 0.0 || dy != 0.0) {
                if i.pointer.primary_down() {
                    self.controls.orbit(dx, dy);
                } else if i.pointer.secondary_down() || i.pointer.middle_down() {
                    self.controls.pan(dx * ppp, dy * ppp, height);
                }
            }
            if !over_panels {
                for e in &i.events {
                    if let egui::Event::MouseWheel { unit, delta, .. } = e {
                        let per = match unit {
                            egui::MouseWheelUnit::Point => 1.0,
                            egui::MouseWheelUnit::Line => 40.0,
                            egui::MouseWheelUnit::Page => 400.0,
                        };
                        self.controls.dolly(delta.y as f64 * per);
                    }
                }
            }
            if !typing {
                use egui::Key;
                let axis =
                    |plus: Key, minus: Key| (i.key_down(plus) as i32 - i.key_down(minus) as i32) as f64;
                let dir = DVec3::new(axis(Key::D, Key::A), axis(Key::E, Key::Q), axis(Key::W, Key::S));
                if dir != DVec3::ZERO {
                    self.controls.fly(dir, dt);
                }
            }
        });
    }

    fn panels(&mut self, ui: &mut egui::Ui, actions: &mut Vec<Action>) {
        let ctx = ui.ctx().clone();
        egui::Window::new("wgnerf").default_pos([8.0, 8.0]).default_width(260.0).show(&ctx, |ui| {
            ui.label(&self.status);
            match &self.source {
                Source::Model(m) => {
                    ui.label(format!("{} model, step {}", self.scene.model, m.step()));
                }
                Source::Live(link) => link.panel(ui, self.scene.model),
            }
            ui.separator();
            let mut fov = self.controls.fov_deg();
            if ui.add(egui::Slider::new(&mut fov, 5.0..=150.0).text("field of view °")).changed() {
                self.controls.set_fov_deg(fov);
            }
            let top = (self.controls.distance * 10.0).max(1e-3);
            ui.add(
                egui::Slider::new(&mut self.controls.speed, 1e-3..=top).logarithmic(true).text("fly speed"),
            );
            ui.horizontal(|ui| {
                if ui.button("reset").clicked() {
                    actions.push(Action::Reset);
                }
                if ui.button("nearest camera").clicked() {
                    self.snap_to_nearest();
                }
                if ui.button("next camera").clicked() {
                    actions.push(Action::NextCamera);
                }
            });
            let before = self.display;
            ui.horizontal(|ui| {
                ui.selectable_value(&mut self.display, Shown::Colour, "colour");
                ui.selectable_value(&mut self.display, Shown::Depth, "depth");
                ui.selectable_value(&mut self.display, Shown::Opacity, "opacity");
            });
            if let wgnerf::model::Show::Depth { near, far } = self.show() {
                ui.label(format!("depth {near:.2} (blue) to {far:.2} (red)"));
            }
            if self.display != before {
                self.refiner.restart();
            }
            self.crop_panel(ui);
            if ui
                .button("save view")
                .on_hover_text("the view at full resolution, as a PNG beside the checkpoint")
                .clicked()
            {
                actions.push(Action::SaveView(self.free_file("view", "png")));
            }
            if let Some(c) = self.scene.cameras.get(self.camera_index) {
                ui.label(format!(
                    "camera {} of {}: {}",
                    self.camera_index + 1,
                    self.scene.cameras.len(),
                    c.name
                ));
            }
            ui.small("drag: orbit · right/middle drag: pan · wheel: dolly · WASD QE: fly");
            ui.separator();
            ui.heading("camera path");
            let mut delete = None;
            let mut down = None;
            let mut retime = None;
            for (i, k) in self.path.keys.iter().enumerate() {
                ui.horizontal(|ui| {
                    ui.label(format!("{i}"));
                    let mut t = k.time;
                    if ui.add(egui::DragValue::new(&mut t).speed(0.05).suffix(" s")).changed() {
                        retime = Some((i, t));
                    }
                    if ui.small_button("down").clicked() {
                        down = Some(i);
                    }
                    if ui.small_button("delete").clicked() {
                        delete = Some(i);
                    }
                });
            }
            if let Some((i, t)) = retime {
                self.path.retime(i, t);
            }
            if let Some(i) = down {
                self.path.move_down(i);
            }
            if let Some(i) = delete {
                self.path.delete(i);
            }
            ui.horizontal(|ui| {
                if ui.button("add keyframe").clicked() {
                    actions.push(Action::AddKeyframe);
                }
                let playing = self.preview.is_some();
                if ui
                    .add_enabled(
                        self.path.keys.len() > 1,
                        egui::Button::new(if playing { "stop" } else { "play" }),
                    )
                    .clicked()
                {
                    self.preview = if playing { None } else { Some(0.0) };
                }
                if ui.add_enabled(!self.path.keys.is_empty(), egui::Button::new("save path")).clicked() {
                    actions.push(Action::SavePath(self.free_file("camera_path", "json")));
                }
            });
        });
    }

    /// The crop box: on or off, and each axis's range within the scene cube.
    fn crop_panel(&mut self, ui: &mut egui::Ui) {
        let (Some(cube), Some(mut b)) = (self.scene.cube, self.crop_box) else { return };
        let mut on = self.crop_on;
        ui.checkbox(&mut on, "crop box")
            .on_hover_text("hide what lies outside the box; render and export mesh take it as --crop");
        if on {
            for (a, name) in ["x", "y", "z"].iter().enumerate() {
                let speed = (cube.hi[a] - cube.lo[a]) / 200.0;
                ui.horizontal(|ui| {
                    ui.label(*name);
                    ui.add(egui::DragValue::new(&mut b.lo[a]).speed(speed).range(cube.lo[a]..=b.hi[a]));
                    ui.add(egui::DragValue::new(&mut b.hi[a]).speed(speed).range(b.lo[a]..=cube.hi[a]));
                });
            }
            ui.label(format!(
                "--crop {}",
                b.lo.iter().chain(&b.hi).map(|v| format!("{v:.3}")).collect::<Vec<_>>().join(",")
            ));
        }
        // A box of no thickness is no box: the last edit is kept back until it has some.
        let changed = on != self.crop_on || Some(b) != self.crop_box;
        if changed && (0..3).all(|a| b.lo[a] < b.hi[a]) {
            self.crop_on = on;
            self.crop_box = Some(b);
            self.refiner.restart();
        }
    }

    /// The crop box the views keep to now.
    fn crop(&self) -> Option<Aabb> {
        self.crop_box.filter(|_| self.crop_on)
    }

    /// What the views show now; depth over the scene's extent as seen from the camera.
    fn show(&self) -> wgnerf::model::Show {
        use wgnerf::model::Show;
        match self.display {
            Shown::Colour => Show::Colour,
            Shown::Opacity => Show::Opacity,
            Shown::Depth => {
                let d = (self.controls.eye - self.scene.centre).length();
                let r = self.scene.radius;
                Show::Depth { near: (d - r).max(0.01 * r) as f32, far: (d + r) as f32 }
            }
        }
    }

    /// `stem_NNNN.ext` beside the checkpoint, the first such name not taken.
    fn free_file(&self, stem: &str, ext: &str) -> PathBuf {
        let dir = self.scene.run.clone().unwrap_or_default();
        (0..).map(|i| dir.join(format!("{stem}_{i:04}.{ext}"))).find(|p| !p.exists()).expect("a free name")
    }

    fn act(&mut self, action: Action) -> Result<()> {
        match action {
            Action::AddKeyframe => self.path.add(&self.controls),
            Action::SavePath(file) => {
                let (w, h) = self.view_size();
                let frames = self.path.frames(PATH_FPS, w, h);
                wgnerf::camera_path::write_camera_path(&file, &frames)?;
                self.status = format!("saved {} frames to {}", frames.len(), file.display());
                eprintln!("{}", self.status);
            }
            Action::Screenshot(file) => self.screenshot = Some(Shot { file, exit: false, panels: true }),
            Action::SaveView(file) => self.screenshot = Some(Shot { file, exit: false, panels: false }),
            Action::NextCamera => {
                if !self.scene.cameras.is_empty() {
                    self.camera_index = (self.camera_index + 1) % self.scene.cameras.len();
                    let cam = &self.scene.cameras[self.camera_index].camera;
                    self.controls = Controls::from_camera(cam, self.scene.centre, self.scene.up);
                }
            }
            Action::Reset => {
                self.controls = Controls::from_camera(&self.scene.start, self.scene.centre, self.scene.up);
            }
            Action::Show(shown) => {
                self.display = shown;
                self.refiner.restart();
            }
            Action::Quit => self.quit = true,
        }
        Ok(())
    }

    fn snap_to_nearest(&mut self) {
        let eye = self.controls.eye;
        let nearest = self.scene.cameras.iter().enumerate().min_by(|a, b| {
            let d = |c: &super::NamedCamera| (c.camera.origin() - eye).length();
            d(a.1).total_cmp(&d(b.1))
        });
        if let Some((i, c)) = nearest {
            self.camera_index = i;
            self.controls = Controls::from_camera(&c.camera, self.scene.centre, self.scene.up);
        }
    }

    /// The finished level behind, and the rows of the level being built over it.
    fn paint_view(&self, ctx: &egui::Context) {
        let painter = ctx.layer_painter(egui::LayerId::background());
        let rect = ctx.content_rect();
        let uv = egui::Rect::from_min_max(egui::pos2(0.0, 0.0), egui::pos2(1.0, 1.0));
        if let Some(t) = &self.shown {
            painter.image(t.id, rect, uv, egui::Color32::WHITE);
        }
        if let (Some(t), Some((level, rows))) = (&self.building, self.refiner.building()) {
            if rows > 0 && t.level == level {
                let f = rows as f32 / level.height as f32;
                let part = egui::Rect::from_min_max(
                    rect.min,
                    egui::pos2(rect.max.x, rect.min.y + rect.height() * f),
                );
                painter.image(
                    t.id,
                    part,
                    egui::Rect::from_min_max(egui::pos2(0.0, 0.0), egui::pos2(1.0, f)),
                    egui::Color32::WHITE,
                );
            }
        }
    }

    /// Takes the bands the GPU is done with, in order.
    fn collect_band(&mut self) -> Result<()> {
        self.ctx
            .device
            .poll(wgpu::PollType::Poll)
            .map_err(|e| Error::Gpu(format!("polling the GPU failed: {e}")))?;
        while self.in_flight.front().is_some_and(|f| f.done.load(Ordering::Acquire)) {
            let f = self.in_flight.pop_front().expect("checked");
            self.band_done(f);
        }
        Ok(())
    }

    fn band_done(&mut self, f: InFlight) {
        let now = Instant::now();
        let seconds = (now - f.submitted.max(self.last_done)).as_secs_f64();
        self.last_done = now;
        let shown_before = self.refiner.shown();
        self.refiner.done(&f.band, seconds);
        if self.refiner.shown() != shown_before && self.refiner.shown() == Some(f.band.level) {
            if let Some(Some(t0)) = self.timings.take() {
                let l = f.band.level;
                eprintln!(
                    "level 1/{} ({}x{}): {:.3} s",
                    l.divisor,
                    l.width,
                    l.height,
                    t0.elapsed().as_secs_f64()
                );
                self.timings = Some(None);
            }
            if let Some(old) = self.shown.take() {
                self.painter.free_texture(&old.id);
            }
            self.shown = self.building.take();
        }
        let (w, h) = self.view_size();
        let level = self
            .refiner
            .shown()
            .map_or("none yet".into(), |l| format!("1/{} ({}x{})", l.divisor, l.width, l.height));
        let rate = self.refiner.rate().map_or(String::new(), |r| format!(", {:.0} px/s", r));
        self.status = format!("{w}x{h}, shown {level}, frame {:.0} ms{rate}", self.frame_seconds * 1000.0);
    }

    /// Records and submits the next band, unless two are on the GPU.
    fn submit_band(&mut self) -> Result<()> {
        if self.in_flight.len() >= 2 {
            return Ok(());
        }
        let (w, h) = self.view_size();
        let Some(band) = self.refiner.next_band(w, h) else { return Ok(()) };
        if self.building.as_ref().is_none_or(|t| t.level != band.level) {
            if let Some(old) = self.building.take() {
                self.painter.free_texture(&old.id);
            }
            let texture = self.ctx.device.create_texture(&wgpu::TextureDescriptor {
                label: Some("view level"),
                size: wgpu::Extent3d {
                    width: band.level.width,
                    height: band.level.height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: VIEW_FORMAT,
                usage: wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            });
            let view = texture.create_view(&Default::default());
            let id = self.painter.register_native_texture(&self.ctx.device, &view, wgpu::FilterMode::Linear);
            self.building = Some(LevelTexture { level: band.level, texture, id });
        }
        if band.rows.start == 0 {
            if let Some(t) = self.timings.as_mut() {
                *t = Some(Instant::now());
            }
        }
        let target = &self.building.as_ref().expect("made above").texture;
        let camera = self.camera(band.level.width, band.level.height);
        // A camera no render takes (a window so wide that its rays spread over a half-space,
        // a camera flown past 1e7) is said in the panel; the last view stays and the run
        // trains on until the camera is one again.
        if let Err(reason) = camera.check() {
            if let Some(shot) = &self.screenshot {
                // It would wait for a view that never comes.
                return Err(Error::bad_file(
                    &shot.file,
                    format!("no screenshot: this view cannot be drawn: {reason}"),
                ));
            }
            self.status = format!("this view cannot be drawn: {reason}");
            return Ok(());
        }
        let done = Arc::new(AtomicBool::new(false));
        let show = self.show();
        let crop = self.crop();
        match &mut self.source {
            Source::Model(model) => {
                if model.crop() != crop {
                    model.set_crop(crop)?;
                }
                let mut encoder = self.ctx.device.create_command_encoder(&Default::default());
                model.record_rows_into_texture(&camera, band.rows.clone(), show, target, &mut encoder)?;
                self.ctx.queue.submit([encoder.finish()]);
                let flag = done.clone();
                self.ctx.queue.on_submitted_work_done(move || flag.store(true, Ordering::Release));
            }
            Source::Live(link) => {
                if !link.request(camera, band.rows.clone(), show, crop, target.clone(), done.clone()) {
                    // Training has ended: the run's checkpoint is the model from now on.
                    return self.show_checkpoint();
                }
            }
        }
        self.in_flight.push_back(InFlight { band, submitted: Instant::now(), done });
        Ok(())
    }

    /// Goes on from the live run's final checkpoint.
    fn show_checkpoint(&mut self) -> Result<()> {
        let run = self.scene.run.clone().unwrap_or_default();
        let model = Model::load(self.ctx.clone(), &run, RenderOptions::default())?;
        self.status = format!("training ended at step {}: showing its checkpoint", model.step());
        self.source = Source::Model(model);
        self.refiner.restart();
        Ok(())
    }

    /// egui's frame into the surface (and, for a due screenshot, into a texture read back).
    fn draw(&mut self, egui_ctx: &egui::Context, output: egui::FullOutput) -> Result<()> {
        let device = &self.ctx.device;
        let queue = &self.ctx.queue;
        let jobs = egui_ctx.tessellate(output.shapes, output.pixels_per_point);
        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [self.config.width, self.config.height],
            pixels_per_point: output.pixels_per_point,
        };
        for (id, deltas) in &output.textures_delta.set {
            for delta in deltas {
                self.painter.update_texture(device, queue, *id, delta);
            }
        }
        let frame = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(f) | wgpu::CurrentSurfaceTexture::Suboptimal(f) => Some(f),
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                self.surface.configure(device, &self.config);
                None
            }
            _ => None,
        };
        // A screenshot once the view is whole and on screen (the band in flight is not).
        let capture = self.screenshot.is_some()
            && self.refiner.finished()
            && self.shown.as_ref().is_some_and(|t| t.level.divisor == 1);
        let mut encoder = device.create_command_encoder(&Default::default());
        let extra = self.painter.update_buffers(device, queue, &mut encoder, &jobs, &screen);
        let shot = capture.then(|| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some("screenshot"),
                size: wgpu::Extent3d {
                    width: self.config.width,
                    height: self.config.height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: self.config.format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            })
        });
        let surface_view = frame.as_ref().map(|f| f.texture.create_view(&Default::default()));
        let shot_view = shot.as_ref().map(|t| t.create_view(&Default::default()));
        for view in surface_view.iter().chain(&shot_view) {
            let mut pass = encoder
                .begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("egui"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                            store: wgpu::StoreOp::Store,
                        },
                    })],
                    depth_stencil_attachment: None,
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                })
                .forget_lifetime();
            self.painter.render(&mut pass, &jobs, &screen);
        }
        queue.submit(extra.into_iter().chain([encoder.finish()]));
        if let Some(f) = frame {
            self.window.pre_present_notify();
            queue.present(f);
        }
        for id in &output.textures_delta.free {
            self.painter.free_texture(id);
        }
        if let Some((texture, Shot { file, exit, .. })) =
            shot.and_then(|t| Some((t, self.screenshot.take()?)))
        {
            save_texture(&self.ctx, &texture, &file)?;
            eprintln!("screenshot -> {}", file.display());
            if exit {
                self.quit = true;
            }
        }
        Ok(())
    }
}

/// Saves an 8-bit RGBA or BGRA `texture` as an RGB PNG.
fn save_texture(ctx: &GpuContext, texture: &wgpu::Texture, file: &Path) -> Result<()> {
    let bytes = ctx.read_texture(texture, 4)?;
    let bgr =
        matches!(texture.format(), wgpu::TextureFormat::Bgra8Unorm | wgpu::TextureFormat::Bgra8UnormSrgb);
    let rgb: Vec<u8> =
        bytes.chunks(4).flat_map(|p| if bgr { [p[2], p[1], p[0]] } else { [p[0], p[1], p[2]] }).collect();
    let img =
        wgnerf::picture::Rgb::from_raw(texture.width(), texture.height(), rgb).expect("the texture's size");
    wgnerf::picture::save(&img, file)
}
