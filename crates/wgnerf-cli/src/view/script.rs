//! Scripted input, so tests can drive the viewer: a JSON list of steps, each at `t` seconds
//! after the first frame or later (one step a frame, in order). Pointer, button, wheel and key steps become the same egui input events
//! a person's hand makes; the rest are the panels' actions.
//!
//! ```json
//! [{"t": 0.0, "move": [200, 200]}, {"t": 0.1, "press": "left"},
//!  {"t": 0.5, "move": [260, 200]}, {"t": 0.6, "release": "left"},
//!  {"t": 1.0, "key": "W", "down": true}, {"t": 1.5, "key": "W", "down": false},
//!  {"t": 2.0, "scroll": 40}, {"t": 2.5, "action": "add keyframe"},
//!  {"t": 3.0, "action": "save path", "path": "path.json"}, {"t": 4.0, "action": "quit"}]
//! ```

use std::path::{Path, PathBuf};

use wgnerf::{Error, Result};

/// What the view shows (the depth range follows the camera).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shown {
    Colour,
    Depth,
    Opacity,
}

/// What a panel button does (the script names them as the buttons are labelled).
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    AddKeyframe,
    SavePath(PathBuf),
    /// Saves the window's pixels, panels and all, once the view is at full resolution.
    Screenshot(PathBuf),
    /// Saves the view alone (panels hidden) at full resolution.
    SaveView(PathBuf),
    NextCamera,
    Reset,
    Show(Shown),
    Quit,
}

/// One step's effect.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    Event(egui::Event),
    Action(Action),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub t: f64,
    pub input: Input,
}

/// The steps of `file`, in time order.
pub fn read(file: &Path) -> Result<Vec<Step>> {
    let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, e))?;
    parse(&text).map_err(|e| Error::bad_file(file, e))
}

/// The steps of a script's text (errors name the step).
pub fn parse(text: &str) -> std::result::Result<Vec<Step>, String> {
    let steps: Vec<serde_json::Value> =
        serde_json::from_str(text).map_err(|e| format!("not a JSON list of steps: {e}"))?;
    let mut pointer = egui::Pos2::ZERO;
    let mut out = Vec::with_capacity(steps.len());
    for (i, s) in steps.iter().enumerate() {
        let step = |m: String| format!("step {i}: {m}");
        let t = s.get("t").and_then(|t| t.as_f64()).filter(|t| t.is_finite() && *t >= 0.0);
        let t = t.ok_or_else(|| step("needs \"t\", seconds at or after 0".into()))?;
        let num = |v: &serde_json::Value| v.as_f64().filter(|x| x.is_finite()).map(|x| x as f32);
        let input = if let Some(at) = s.get("move") {
            let xy = at
                .as_array()
                .filter(|a| a.len() == 2)
                .and_then(|a| Some(egui::pos2(num(&a[0])?, num(&a[1])?)));
            pointer = xy.ok_or_else(|| step("\"move\" takes [x, y] in points".into()))?;
            Input::Event(egui::Event::PointerMoved(pointer))
        } else if let Some((b, pressed)) =
            s.get("press").map(|b| (b, true)).or(s.get("release").map(|b| (b, false)))
        {
            let button = match b.as_str() {
                Some("left") => egui::PointerButton::Primary,
                Some("right") => egui::PointerButton::Secondary,
                Some("middle") => egui::PointerButton::Middle,
                _ => return Err(step("a button is \"left\", \"right\" or \"middle\"".into())),
            };
            Input::Event(egui::Event::PointerButton {
                pos: pointer,
                button,
                pressed,
                modifiers: Default::default(),
            })
        } else if let Some(dy) = s.get("scroll") {
            let dy = num(dy)
                .ok_or_else(|| step("\"scroll\" takes points (positive: towards the scene)".into()))?;
            Input::Event(egui::Event::MouseWheel {
                unit: egui::MouseWheelUnit::Point,
                delta: egui::vec2(0.0, dy),
                phase: egui::TouchPhase::Move,
                source: egui::MouseWheelSource::Wheel,
                modifiers: Default::default(),
            })
        } else if let Some(k) = s.get("key") {
            let name = k.as_str().unwrap_or_default();
            let key = egui::Key::from_name(name).ok_or_else(|| step(format!("no key named {k}")))?;
            let pressed = s
                .get("down")
                .and_then(|d| d.as_bool())
                .ok_or_else(|| step("a key step needs \"down\": true or false".into()))?;
            Input::Event(egui::Event::Key {
                key,
                physical_key: None,
                pressed,
                repeat: false,
                modifiers: Default::default(),
            })
        } else if let Some(a) = s.get("action") {
            let path = || {
                s.get("path")
                    .and_then(|p| p.as_str())
                    .map(PathBuf::from)
                    .ok_or_else(|| step(format!("{a} needs a \"path\"")))
            };
            Input::Action(match a.as_str().unwrap_or_default() {
                "add keyframe" => Action::AddKeyframe,
                "save path" => Action::SavePath(path()?),
                "screenshot" => Action::Screenshot(path()?),
                "save view" => Action::SaveView(path()?),
                "next camera" => Action::NextCamera,
                "reset" => Action::Reset,
                "show colour" => Action::Show(Shown::Colour),
                "show depth" => Action::Show(Shown::Depth),
                "show opacity" => Action::Show(Shown::Opacity),
                "quit" => Action::Quit,
                _ => {
                    return Err(step(format!(
                        "no action {a} (add keyframe, save path, screenshot, save view, next camera, reset, show colour, show depth, show opacity, quit)"
                    )))
                }
            })
        } else {
            return Err(step("no event: move, press, release, scroll, key or action".into()));
        };
        out.push(Step { t, input });
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripts_parse_into_events_and_actions() {
        let steps = parse(
            r#"[{"t": 0.2, "press": "left"}, {"t": 0, "move": [10, 20]}, {"t": 1, "scroll": -5},
                {"t": 2, "key": "W", "down": true}, {"t": 3, "action": "save path", "path": "p.json"}]"#,
        )
        .unwrap();
        assert_eq!(steps[0].input, Input::Event(egui::Event::PointerMoved(egui::pos2(10.0, 20.0))));
        // A press is where the pointer was moved last, in script order.
        assert!(matches!(steps[1].input, Input::Event(egui::Event::PointerButton { pressed: true, .. })));
        assert_eq!(steps[4].input, Input::Action(Action::SavePath("p.json".into())));
    }

    #[test]
    fn bad_steps_are_named() {
        for (text, says) in [
            ("{}", "not a JSON list"),
            (r#"[{"move": [1, 2]}]"#, "step 0: needs \"t\""),
            (r#"[{"t": 0}, {"t": 1, "press": "thumb"}]"#, "step 0: no event"),
            (r#"[{"t": 1, "press": "thumb"}]"#, "step 0: a button"),
            (r#"[{"t": 1, "key": "Nope", "down": true}]"#, "no key named"),
            (r#"[{"t": 1, "action": "screenshot"}]"#, "needs a \"path\""),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
