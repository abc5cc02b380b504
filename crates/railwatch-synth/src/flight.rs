//! A synthetic drone flight: the camera takes off, climbs while arcing round
//! the front and sides of one building, sweeps up and down its floors, and
//! lands, rendered at 24 fps and piped as raw RGB into the `ffmpeg` program
//! (H.264 MP4), with a COCO data set labelling every frame.
//!
//! The scene and its shadow map are built once and reused for all frames;
//! frames are rendered in parallel in small batches and written in order.
//! The back of the building is never built, so the orbit is an arc in front
//! (the drone never flies behind the building).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use railwatch_core::dataset::Dataset;
use railwatch_core::Progress;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::{json, Map};

use crate::building::BuildingSpec;
use crate::camera::Camera;
use crate::labels::{label, LabelParams};
use crate::math::{v3, V3};
use crate::photo::{develop, Photo};
use crate::rng::Rng;
use crate::style::Style;
use crate::world::{build_world, render_with, sample_light, shadow_map};
use crate::{to_coco, SynthError};

/// Parameters of a flight video.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FlightConfig {
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    /// Total length, seconds.
    pub duration_s: f32,
    /// Take-off climb and final descent, seconds each.
    pub climb_s: f32,
    pub seed: u64,
    pub style: Style,
    /// Samples per pixel (1 keeps long flights fast).
    pub spp: usize,
    pub shadow_res: usize,
    /// Half-angle of the arc flown round the building, degrees.
    pub arc_deg: f32,
    /// Floors in view at cruise.
    pub floors_in_view: f32,
    /// The ffmpeg program.
    pub ffmpeg: PathBuf,
    /// Frames rendered in parallel before writing.
    pub batch: usize,
    /// Texture coarseness (1 full detail; larger renders faster).
    pub texture_coarseness: f32,
    pub labels: LabelParams,
}

impl Default for FlightConfig {
    fn default() -> Self {
        FlightConfig {
            width: 1280,
            height: 720,
            fps: 24,
            duration_s: 60.0,
            climb_s: 20.0,
            seed: 1,
            style: Style::Default,
            spp: 1,
            shadow_res: 1536,
            arc_deg: 45.0,
            floors_in_view: 5.0,
            ffmpeg: PathBuf::from("ffmpeg"),
            batch: 8,
            texture_coarseness: 4.0,
            labels: LabelParams::default(),
        }
    }
}

fn smooth(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// The camera at time `t` seconds.
fn camera_at(cfg: &FlightConfig, b: &BuildingSpec, t: f32, hfov: f32) -> Camera {
    let dur = cfg.duration_s.max(1.0);
    let climb = cfg.climb_s.clamp(0.0, dur * 0.45);
    let vfov = 2.0 * ((0.5 * hfov).tan() * cfg.height as f32 / cfg.width as f32).atan();
    let span = cfg.floors_in_view.max(1.0) * b.fh;
    let radius = span / (2.0 * (0.5 * vfov).tan()) + b.d * 0.5;
    let centre = v3(b.w * 0.5, 0.0, -b.d * 0.5);
    // Arc angle sweeps from -arc to +arc over the flight.
    let phase = t / dur;
    let ang = cfg.arc_deg.to_radians() * (2.0 * phase - 1.0);
    let cruise_lo = (0.6 * span).min(b.top());
    let cruise_hi = (b.top() - 0.3 * span).max(cruise_lo);
    let y = if t < climb {
        1.5 + (cruise_lo - 1.5) * smooth(t / climb.max(1e-3))
    } else if t > dur - climb {
        1.5 + (cruise_lo - 1.5) * smooth((dur - t) / climb.max(1e-3))
    } else {
        let mid = (t - climb) / (dur - 2.0 * climb).max(1e-3);
        cruise_lo + (cruise_hi - cruise_lo) * (0.5 - 0.5 * (std::f32::consts::TAU * mid).cos())
    };
    let eye = centre + v3(ang.sin() * radius, y, ang.cos() * radius);
    let look = v3(
        centre.x + 0.3 * b.w * ang.sin().clamp(-1.0, 1.0) * 0.5,
        (y + 0.3 * b.fh).min(b.top() + 1.0),
        0.0,
    );
    let f = (look - eye).norm();
    let yaw = f.x.atan2(-f.z);
    let pitch = f.y.clamp(-0.99, 0.99).asin();
    let roll = 0.012 * (t * 1.3).sin();
    Camera::look(eye, yaw, pitch, roll, hfov, cfg.width, cfg.height)
}

/// Renders the flight to `out_video` (MP4 via ffmpeg) and returns the labels of every frame.
///
/// The video is written to a temporary name beside `out_video` and renamed at
/// the end. Image records are named `<video file name>#frame=<n>` and carry
/// `frame` and `time_s` in `extra`.
///
/// # Errors
/// A bad config, ffmpeg missing or failing, or the rename failing.
pub fn render_flight(
    out_video: &Path,
    cfg: &FlightConfig,
    progress: &dyn Progress,
) -> Result<Dataset, SynthError> {
    if cfg.width < 64 || cfg.height < 64 || cfg.width % 2 != 0 || cfg.height % 2 != 0 {
        return Err(SynthError::Config(format!(
            "flight size {}x{} must be even and at least 64",
            cfg.width, cfg.height
        )));
    }
    if cfg.fps == 0 || cfg.duration_s.is_nan() || cfg.duration_s <= 0.0 {
        return Err(SynthError::Config(
            "flight needs fps > 0 and duration > 0".into(),
        ));
    }
    let style = cfg.style.for_scene(crate::scene_draw(cfg.seed));
    let knobs = style.knobs();
    let mut rng = Rng::from_keys(&[cfg.seed, 0x666c_6967_6874]);
    let mut b = BuildingSpec::sample(&mut rng.fork(10));
    b.nf = b.nf.max(6);
    let (light, atmos) = sample_light(&mut rng.fork(12), &knobs);
    let hfov = rng.fork(11).range(65.0, 80.0).to_radians();
    let front = v3(b.w * 0.5, 10.0, 60.0);
    let mut world = build_world(
        &mut rng.fork(13),
        &knobs,
        b.clone(),
        light,
        atmos,
        None,
        front,
    );
    world.px_scale = cfg.texture_coarseness.max(0.1);
    let shadow = shadow_map(&world, cfg.shadow_res);
    let mut photo = Photo::sample(&mut rng.fork(14), &knobs);
    // The encoder softens frames already; blur would only cost time.
    photo.motion_px = 0.0;
    photo.blur_sigma = 0.0;
    photo.ev = photo.ev.clamp(-0.4, 0.4);

    let n_frames = (cfg.duration_s * cfg.fps as f32).round() as usize;
    let name = out_video
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "flight.mp4".into());
    let tmp = out_video.with_file_name(format!(".{name}.partial.mp4"));
    if let Some(dir) = out_video.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| SynthError::Ffmpeg(format!("{}: {e}", dir.display())))?;
    }
    let mut child = Command::new(&cfg.ffmpeg)
        .args([
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
        ])
        .arg(format!("{}x{}", cfg.width, cfg.height))
        .args([
            "-r",
            &cfg.fps.to_string(),
            "-i",
            "-",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-preset",
            "veryfast",
        ])
        .arg(&tmp)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| SynthError::Ffmpeg(format!("cannot start {}: {e}", cfg.ffmpeg.display())))?;
    let mut ds = Dataset::new_posts();
    progress.start("rendering flight frames", n_frames as u64);
    let result = (|| -> Result<(), SynthError> {
        let mut stdin = child
            .stdin
            .take()
            .ok_or_else(|| SynthError::Ffmpeg("no stdin pipe".into()))?;
        let batch = cfg.batch.max(1);
        let mut next_ann = 1u64;
        for start in (0..n_frames).step_by(batch) {
            let end = (start + batch).min(n_frames);
            let frames: Vec<_> = (start..end)
                .into_par_iter()
                .map(|i| {
                    let t = i as f32 / cfg.fps as f32;
                    let cam = camera_at(cfg, &b, t, hfov);
                    let (fr, lin) = render_with(&world, &cam, cfg.spp, shadow.as_ref());
                    let lab = label(&world.scene, &cam, &fr, &cfg.labels);
                    let img = develop(
                        lin,
                        cfg.width,
                        cfg.height,
                        &photo,
                        &mut Rng::from_keys(&[cfg.seed, i as u64, 77]),
                    );
                    (i, t, cam, lab, img)
                })
                .collect();
            for (i, t, cam, lab, img) in frames {
                stdin
                    .write_all(img.as_raw())
                    .map_err(|e| SynthError::Ffmpeg(format!("writing frame {i}: {e}")))?;
                let mut extra = Map::new();
                extra.insert("frame".into(), json!(i));
                extra.insert("time_s".into(), json!(t));
                extra.insert("style".into(), json!(style));
                extra.insert("seed".into(), json!(cfg.seed));
                let (rec, anns) =
                    to_coco(&lab, &cam, i as u64 + 1, format!("{name}#frame={i}"), extra);
                for mut a in anns {
                    a.id = next_ann;
                    next_ann += 1;
                    ds.annotations.push(a);
                }
                ds.images.push(rec);
                progress.inc(1);
            }
        }
        drop(stdin);
        Ok(())
    })();
    let out = child
        .wait_with_output()
        .map_err(|e| SynthError::Ffmpeg(format!("waiting for ffmpeg: {e}")))?;
    progress.finish();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    if !out.status.success() {
        let _ = std::fs::remove_file(&tmp);
        return Err(SynthError::Ffmpeg(format!(
            "exited with {}: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    std::fs::rename(&tmp, out_video).map_err(|e| {
        SynthError::Ffmpeg(format!(
            "renaming {} to {}: {e}",
            tmp.display(),
            out_video.display()
        ))
    })?;
    ds.extra.insert(
        "info".into(),
        json!({"description": "railwatch synthetic flight", "video": name, "fps": cfg.fps, "config": cfg}),
    );
    Ok(ds)
}

/// The camera path, for tests and previews: the camera at frame `i`.
pub fn flight_camera(cfg: &FlightConfig, i: usize) -> (Camera, V3) {
    let mut rng = Rng::from_keys(&[cfg.seed, 0x666c_6967_6874]);
    let mut b = BuildingSpec::sample(&mut rng.fork(10));
    b.nf = b.nf.max(6);
    let hfov = rng.fork(11).range(65.0, 80.0).to_radians();
    let cam = camera_at(cfg, &b, i as f32 / cfg.fps.max(1) as f32, hfov);
    (cam, cam.c)
}
