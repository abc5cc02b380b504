//! `railwatch synth`: render a labelled synthetic data set or a flight video.

use railwatch::core::Progress;
use railwatch::synth::{self, Style, SynthConfig};

use crate::args::{StyleArg, SynthArgs};
use crate::progress::Bars;
use crate::{usage, Outcome};

pub fn style(s: StyleArg) -> Style {
    match s {
        StyleArg::Easy => Style::Easy,
        StyleArg::Default => Style::Default,
        StyleArg::Hard => Style::Hard,
        StyleArg::Mixed => Style::Mixed,
    }
}

pub fn run(a: SynthArgs, bars: &Bars) -> anyhow::Result<Outcome> {
    super::check_out_dir(&a.out, &[], a.overwrite)?;
    let mut cfg = SynthConfig {
        style: style(a.style),
        seed: a.seed,
        width: a.width,
        height: a.height,
        floors_in_view: a.floors_in_view,
        ..SynthConfig::default()
    };
    if let Some(video) = &a.video {
        if !(a.seconds > 0.0 && a.seconds <= 3600.0) {
            usage!("--seconds must be in (0, 3600], got {}", a.seconds);
        }
        if a.width == 1920 && a.height == 1080 {
            cfg.width = 1280;
            cfg.height = 720;
        }
        let video_path =
            if video.is_absolute() || video.parent().is_some_and(|p| !p.as_os_str().is_empty()) {
                video.clone()
            } else {
                a.out.join(video)
            };
        let flight = railwatch::synth::FlightConfig {
            width: cfg.width,
            height: cfg.height,
            duration_s: a.seconds as f32,
            seed: cfg.seed,
            style: cfg.style,
            ..Default::default()
        };
        let ds = synth::render_flight(&video_path, &flight, bars)?;
        let sidecar = video_path.with_extension("json");
        railwatch::core::fsutil::write_json_atomic(&sidecar, &ds)?;
        bars.message(&format!(
            "wrote {} ({} frames) and {}",
            video_path.display(),
            ds.images.len(),
            sidecar.display()
        ));
        return Ok(Outcome::Ok);
    }
    if let Err(e) = cfg.validate() {
        usage!("{e}");
    }
    if a.train + a.test == 0 {
        usage!("nothing to render: --train and --test are both 0");
    }
    let started = std::time::Instant::now();
    let summary = synth::write_dataset(&a.out, &cfg, a.train, a.test, bars)?;
    let secs = started.elapsed().as_secs_f64();
    bars.message(&format!(
        "wrote {} training images ({} posts) to {} and {} test images ({} posts) to {}; \
         {} posts ignored (less than half visible), {} missing posts labelled; {:.2} s per image",
        summary.train_images,
        summary.train_posts,
        summary.train_json.display(),
        summary.test_images,
        summary.test_posts,
        summary.test_json.display(),
        summary.ignored_posts,
        summary.missing_posts,
        secs / (a.train + a.test) as f64
    ));
    if let Some(sheet) = &a.contact_sheet {
        let test = railwatch::data::coco::load(&summary.test_json, &Default::default())?.dataset;
        let ds = if test.images.is_empty() {
            railwatch::data::coco::load(&summary.train_json, &Default::default())?.dataset
        } else {
            test
        };
        synth::contact_sheet(&ds, 12, sheet)?;
        bars.message(&format!("contact sheet: {}", sheet.display()));
    }
    Ok(Outcome::Ok)
}
