//! `railwatch demo`: the whole job on a built-in synthetic site.
//!
//! [`run`] renders a labelled training and test set and a flight video of a
//! building under construction, trains both detectors and the spacing model,
//! scores every detector and stage on the test set (the paper's table 7),
//! inspects the flight video's keyframes as a user would, and writes the HTML
//! report. Everything goes below one output folder:
//!
//! ```text
//! OUT/data/            train.json, test.json, images/
//! OUT/flight.mp4       the rendered flight, and flight.json its labels
//! OUT/model.json       the trained model
//! OUT/evaluation.json  table 7 on the test set
//! OUT/report/          report.html, annotated/, inspection.json, detections.json
//! ```

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use railwatch_core::{fsutil, DetectorKind, Progress, Stage};
use railwatch_synth::{FlightConfig, Style, SynthConfig};

use crate::batch::{self, BatchOptions, BatchResult};
use crate::evaluation::{self, Table};
use crate::inputs::Input;
use crate::model::Model;
use crate::pipeline::{Pipeline, PipelineOptions};
use crate::training::{self, TrainOptions};

/// Size of the demo.
#[derive(Debug, Clone)]
pub struct DemoConfig {
    pub seed: u64,
    pub train: usize,
    pub test: usize,
    /// Still image size.
    pub width: u32,
    pub height: u32,
    /// Flight video length and size.
    pub flight_seconds: f64,
    pub flight_width: u32,
    pub flight_height: u32,
    /// Take-off and landing, seconds each: rendered, then skipped by the keyframe sampler.
    pub flight_climb_s: f64,
}

impl Default for DemoConfig {
    fn default() -> Self {
        // Sized to finish in about five minutes on two cores: 720p stills, a short
        // 960x540 flight with 8 s take-off and landing (the paper's flights skip 20 s).
        Self {
            seed: 7,
            train: 16,
            test: 6,
            width: 1280,
            height: 720,
            flight_seconds: 40.0,
            flight_width: 960,
            flight_height: 540,
            flight_climb_s: 8.0,
        }
    }
}

/// What the demo made.
#[derive(Debug)]
pub struct DemoOutput {
    pub report: PathBuf,
    pub model: PathBuf,
    pub table: Table,
    pub flight: BatchResult,
}

/// Why the demo stopped.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("rendering the synthetic site: {0}")]
    Synth(#[from] railwatch_synth::SynthError),
    #[error("reading the rendered labels: {0}")]
    Data(#[from] railwatch_data::DataError),
    #[error("training: {0}")]
    Train(#[from] training::TrainError),
    #[error("{0}")]
    Model(#[from] crate::model::ModelError),
    #[error("{0}")]
    Write(#[from] fsutil::WriteError),
    #[error("{0}")]
    Report(#[from] crate::reporting::ReportError),
}

/// Runs the demo into `out`; see the module documentation.
pub fn run(out: &Path, cfg: &DemoConfig, progress: &dyn Progress) -> Result<DemoOutput, DemoError> {
    let started = std::time::Instant::now();
    let elapsed = || format!("[{:.0} s]", started.elapsed().as_secs_f64());
    let data_dir = out.join("data");
    let scene = SynthConfig {
        width: cfg.width,
        height: cfg.height,
        style: Style::Default,
        seed: cfg.seed,
        ..SynthConfig::default()
    };
    progress.message(&format!(
        "{} 1/5 rendering {} training and {} test images of synthetic sites into {}",
        elapsed(),
        cfg.train,
        cfg.test,
        data_dir.display()
    ));
    let summary = railwatch_synth::write_dataset(&data_dir, &scene, cfg.train, cfg.test, progress)?;

    let flight_path = out.join("flight.mp4");
    progress.message(&format!(
        "{} 2/5 rendering a {:.0} s flight video around a building: {}",
        elapsed(),
        cfg.flight_seconds,
        flight_path.display()
    ));
    let flight_cfg = FlightConfig {
        width: cfg.flight_width,
        height: cfg.flight_height,
        duration_s: cfg.flight_seconds as f32,
        climb_s: cfg.flight_climb_s as f32,
        seed: cfg.seed ^ 0x5eed,
        style: Style::Default,
        ..Default::default()
    };
    let flight_labels = railwatch_synth::render_flight(&flight_path, &flight_cfg, progress)?;
    fsutil::write_json_atomic(&flight_path.with_extension("json"), &flight_labels)?;

    progress.message(&format!(
        "{} 3/5 training the cascade, the linear SVM, the floor filter and the spacing model",
        elapsed()
    ));
    let train_ds = railwatch_data::coco::load(&summary.train_json, &Default::default())?.dataset;
    let trained = training::train(
        &train_ds,
        &summary.train_json,
        &TrainOptions {
            seed: cfg.seed,
            ..Default::default()
        },
        progress,
    )?;
    let model_path = out.join("model.json");
    trained.model.save(&model_path)?;
    let model = Model::load(&model_path)?;

    progress.message(&format!(
        "{} 4/5 evaluating every detector and stage on the test images",
        elapsed()
    ));
    let test_ds = railwatch_data::coco::load(&summary.test_json, &Default::default())?.dataset;
    let table = evaluation::table7(&model, &model_path, &test_ds, 0.5, &[], progress)?;
    fsutil::write_json_atomic(&out.join("evaluation.json"), &table)?;

    progress.message(&format!(
        "{} 5/5 inspecting the flight video's keyframes and writing the report",
        elapsed()
    ));
    let report_dir = out.join("report");
    std::fs::create_dir_all(&report_dir).map_err(|source| fsutil::WriteError {
        path: report_dir.clone(),
        source,
    })?;
    let opts = PipelineOptions {
        detector: DetectorKind::Cascade,
        last_stage: Stage::Spacing,
        ..Default::default()
    };
    let pipeline = Pipeline::new(&model, opts, &model_path)?;
    let inputs = [Input::Video {
        path: flight_path.clone(),
    }];
    let mut bopts = BatchOptions::new(report_dir.clone());
    bopts.keyframes.skip_start_s = cfg.flight_climb_s;
    bopts.keyframes.skip_end_s = cfg.flight_climb_s;
    let (flight, builder) = batch::run(
        &pipeline,
        &inputs,
        &bopts,
        progress,
        &AtomicBool::new(false),
    );
    batch::write_results(&report_dir, &flight)?;
    let builder = builder.unwrap_or_else(|| {
        railwatch_report::ReportBuilder::new(
            &report_dir,
            "Guardrail inspection",
            &crate::reporting::now_utc(),
        )
    });
    let inputs = [flight_path.display().to_string()];
    let ctx = crate::reporting::ReportContext {
        model: &model,
        model_path: &model_path,
        opts: pipeline.options(),
        table: Some(&table),
        gt: None,
        inputs: &inputs,
    };
    let report = crate::reporting::finish(builder, &flight, &ctx)?;
    Ok(DemoOutput {
        report,
        model: model_path,
        table,
        flight,
    })
}
