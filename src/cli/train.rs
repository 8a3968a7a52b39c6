//! `lidarflow train`: drive logs in, a model directory out (weights, card,
//! per-step losses as CSV), with a progress bar showing the running loss.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use lidarflow::detect::DetectConfig;
use lidarflow::error::{Error, Result};
use lidarflow::learn::backbone::NetShape;
use lidarflow::learn::cpu_device;
use lidarflow::learn::dataset::{load, log_name, DataSpec, FrontEnd};
use lidarflow::learn::model::{ModelCard, SegmentModel};
use lidarflow::learn::train::{StepLosses, Task, TrainConfig, TrainObserver, Trainer};
use lidarflow::merge::MergeConfig;
use lidarflow::ClassTable;

/// What `lidarflow train` was asked.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Drive logs (MCAP) with weak labels (`lidarflow simulate`, `convert kitti`).
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// The model directory to write, e.g. models/mine.
    #[arg(long)]
    pub out: PathBuf,
    /// Backbone: range (the range-view U-Net, the default for speed) or
    /// fgnet (the paper's FG-Net-style point network over a voxel sub-cloud).
    #[arg(long, value_parser = ["range", "fgnet"])]
    pub backbone: Option<String>,
    /// Train on every truth label: the fully supervised reference (with
    /// `--task detect`, on the truth's boxes too).
    #[arg(long)]
    pub full: bool,
    /// segment: the segmentation network; detect: with the detection head,
    /// trained on pseudo boxes fitted to the merged segments (never the truth's
    /// boxes, unless --full).
    #[arg(long, value_parser = ["segment", "detect"])]
    pub task: Option<String>,
    /// Start from this model directory's weights (same backbone and class
    /// table; its widths and image layout are kept) instead of fresh ones.
    #[arg(long, value_name = "MODEL_DIR")]
    pub init: Option<PathBuf>,
    /// Passes over the frames (default: the config's, 12).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// A JSON training config; its fields override the defaults (loss weights, lr, refresh, widths).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Train on every n-th frame of each log.
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// Sample this many weak labels per frame from the truth instead of the log's.
    #[arg(long)]
    pub labels: Option<usize>,
    /// burn CPU backend.
    #[arg(long, default_value = "flex", value_parser = ["flex", "ndarray"])]
    pub backend: String,
    /// Seed of weights, order and augmentation (default: the config's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Also log every loss per step as Rerun scalars to this .rrd file.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
}

/// Read a training config: the defaults, overlaid by a JSON file's fields.
fn read_config(path: Option<&Path>) -> Result<TrainConfig> {
    let Some(path) = path else {
        return Ok(TrainConfig::default());
    };
    let text = std::fs::read_to_string(path).map_err(|e| Error::file(path, e))?;
    let overlay: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::msg(format!("{}: not JSON: {e}", path.display())))?;
    overlay_config(overlay).map_err(|e| Error::msg(format!("{}: {e}", path.display())))
}

/// The defaults overlaid by `overlay`'s fields. A key the config does not have
/// is refused: serde would skip it, and a misspelt switch would train the
/// defaults without a word.
fn overlay_config(overlay: serde_json::Value) -> std::result::Result<TrainConfig, String> {
    let mut base = serde_json::to_value(TrainConfig::default()).expect("the config serialises");
    merge_json(&mut base, overlay, "")?;
    serde_json::from_value(base).map_err(|e| format!("not a training config: {e}"))
}

/// Overlay `b`'s fields on `a`, object by object; `at` is the key path so far.
fn merge_json(a: &mut serde_json::Value, b: serde_json::Value, at: &str) -> std::result::Result<(), String> {
    match (a, b) {
        (serde_json::Value::Object(a), serde_json::Value::Object(b)) => {
            for (k, v) in b {
                let key = if at.is_empty() { k.clone() } else { format!("{at}.{k}") };
                let Some(slot) = a.get_mut(&k) else {
                    let known: Vec<&str> = a.keys().map(String::as_str).collect();
                    return Err(format!(
                        "no training setting `{key}` (known here: {})",
                        known.join(", ")
                    ));
                };
                merge_json(slot, v, &key)?;
            }
            Ok(())
        }
        (a, b) => {
            *a = b;
            Ok(())
        }
    }
}

/// Progress bar and loss log.
struct Report {
    bar: ProgressBar,
    csv: std::io::BufWriter<std::fs::File>,
    running: Option<f32>,
    #[cfg(feature = "rerun")]
    rerun: Option<rerun::RecordingStream>,
}

/// The losses of a step as Rerun scalars under `train/loss/…`, on the `step` timeline.
#[cfg(feature = "rerun")]
fn log_scalars(rec: &rerun::RecordingStream, step: usize, lr: f64, l: &StepLosses) {
    rec.set_time_sequence("step", step as i64);
    let named = l
        .terms
        .named()
        .into_iter()
        .chain([("total", l.total), ("lr", lr as f32)]);
    for (name, value) in named {
        let _ = rec.log(format!("train/loss/{name}"), &rerun::Scalars::new([value as f64]));
    }
}

impl TrainObserver for Report {
    fn step(&mut self, epoch: usize, step: usize, lr: f64, losses: &StepLosses) {
        let r = self.running.map_or(losses.total, |r| 0.95 * r + 0.05 * losses.total);
        self.running = Some(r);
        let _ = writeln!(self.csv, "{step},{epoch},{lr:e},{}", losses.csv());
        #[cfg(feature = "rerun")]
        if let Some(rec) = &self.rerun {
            log_scalars(rec, step, lr, losses);
        }
        self.bar.set_message(format!("epoch {} loss {r:.3}", epoch + 1));
        self.bar.inc(1);
        if self.bar.is_hidden() && (step + 1).is_multiple_of(50) {
            // No terminal (a log file, CI): a line now and then instead of the bar.
            eprintln!("step {} epoch {} lr {lr:.1e} running loss {r:.3}", step + 1, epoch + 1);
            let _ = self.csv.flush();
        }
    }

    fn refreshed(&mut self, epoch: usize, a: f32, quality: Option<(f64, f64)>) {
        let measured = quality.map_or(String::new(), |(c, p)| {
            format!(": coverage {c:.3}, precision {p:.3} against the logs' truth")
        });
        let line = format!(
            "epoch {}: pseudo labels grown again with M_seg (a = {a:.2}){measured}",
            epoch + 1
        );
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
    }
}

/// Run `lidarflow train`.
pub fn run(args: &TrainArgs) -> Result<()> {
    if args.data.is_empty() {
        return Err(Error::msg("--data: give at least one drive log"));
    }
    let mut config = read_config(args.config.as_deref())?;
    config.full |= args.full;
    if let Some(e) = args.epochs {
        config.epochs = e;
    }
    if let Some(s) = args.seed {
        config.seed = s;
    }
    if let Some(task) = &args.task {
        config.task = if task == "detect" { Task::Detect } else { Task::Segment };
    }
    if let Some(backbone) = &args.backbone {
        config.backbone = backbone.clone();
    }
    let classes = ClassTable::default();
    let start = args
        .init
        .as_deref()
        .map(|dir| -> Result<ModelCard> {
            let card = SegmentModel::load(dir, &cpu_device("flex")?, &classes)?.card;
            // The weights fix the backbone, the shape and the layout they were trained on.
            config.widths = card.net.widths().to_vec();
            config.view = card.view;
            if let NetShape::Points(points) = &card.net {
                config.points = points.points;
                config.blocks = points.blocks;
            }
            if args.backbone.as_ref().is_some_and(|b| *b != card.backbone) {
                return Err(Error::msg(format!(
                    "{}: a '{}' model cannot start a '{}' run",
                    dir.display(),
                    card.backbone,
                    config.backbone
                )));
            }
            config.backbone = card.backbone.clone();
            Ok(card)
        })
        .transpose()?;
    let net = config.net(classes.len() - 1)?;
    let front = FrontEnd {
        view: config.view,
        net,
        merge: if config.merge {
            MergeConfig::outdoor()
        } else {
            MergeConfig::none()
        },
        detect: (config.task == Task::Detect).then(DetectConfig::default),
        classes: classes.clone(),
        ..FrontEnd::default()
    };
    let spec = DataSpec {
        logs: args.data.clone(),
        stride: args.stride.max(1),
        resample: args.labels,
        seed: config.seed,
        full: config.full,
        share_clicks: config.share_clicks,
        share_from: config.share_from,
    };
    let started = Instant::now();
    let loading = ProgressBar::new_spinner().with_message("preparing frames");
    let mut seen = 0usize;
    let mut frames = load(&spec, &front, |origin| {
        seen += 1;
        loading.set_message(format!("prepared {seen} frames ({origin})"));
        loading.tick();
    })?;
    loading.finish_and_clear();
    let prepared = started.elapsed().as_secs_f64();
    eprintln!("{} frames prepared in {prepared:.0} s", frames.len());
    if config.task == Task::Detect {
        if config.full {
            if let Some(f) = frames.iter().find(|f| f.truth_objects.is_none()) {
                return Err(Error::msg(format!(
                    "{}: --full --task detect trains on the truth's boxes and per-point instances, and this frame \
                     has no instance column in its truth",
                    f.origin
                )));
            }
        }
        let objects = |f: &lidarflow::learn::dataset::TrainingFrame| {
            if config.full {
                f.truth_objects.as_ref()
            } else {
                f.pseudo_objects.as_ref()
            }
            .map_or(0, |o| o.boxes.len())
        };
        let boxes: usize = frames.iter().map(objects).sum();
        eprintln!(
            "{boxes} {} boxes to train the detection head on ({:.1} per frame)",
            if config.full { "truth" } else { "pseudo" },
            boxes as f64 / frames.len().max(1) as f64
        );
        if let Some(q) = lidarflow::learn::train::pseudo_box_quality(&frames).filter(|_| !config.full) {
            eprintln!(
                "pseudo boxes against the logs' truth boxes (bird's-eye IoU ≥ 0.5, same class): {} of {} pseudo \
                 boxes on one, {} of {} truth boxes found (most truth boxes hold no click)",
                q.matched, q.pseudo, q.found, q.truth
            );
        }
    }
    if let Some((c, p)) = lidarflow::learn::train::pseudo_quality(&frames) {
        eprintln!(
            "pseudo labels of the merge (geometry only): coverage {c:.3}, precision {p:.3} against the logs' truth"
        );
    }

    std::fs::create_dir_all(&args.out).map_err(|e| Error::file(&args.out, e))?;
    let csv_path = args.out.join("losses.csv");
    let file = std::fs::File::create(&csv_path).map_err(|e| Error::file(&csv_path, e))?;
    let mut csv = std::io::BufWriter::new(file);
    writeln!(csv, "step,epoch,lr,{}", StepLosses::CSV_HEADER).map_err(|e| Error::file(&csv_path, e))?;
    let bar = ProgressBar::new((config.epochs * frames.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps {elapsed_precise} (eta {eta}) {msg}")
            .expect("a valid template"),
    );
    let mut report = Report {
        bar,
        csv,
        running: None,
        #[cfg(feature = "rerun")]
        rerun: args
            .rerun
            .as_ref()
            .map(|path| {
                rerun::RecordingStreamBuilder::new("lidarflow-train")
                    .save(path)
                    .map_err(|e| Error::msg(format!("{}: cannot start the Rerun recording: {e}", path.display())))
            })
            .transpose()?,
    };
    #[cfg(not(feature = "rerun"))]
    if args.rerun.is_some() {
        return Err(Error::msg("--rerun needs a build with the `rerun` feature"));
    }
    let device = cpu_device(&args.backend)?;
    let mut trainer = Trainer::new(config.clone(), &classes, &device)?;
    if let (Some(card), Some(dir)) = (&start, &args.init) {
        trainer.start_from(&card.net, &lidarflow::learn::model::weights_path(dir))?;
    }
    let training = Instant::now();
    trainer.run(&mut frames, &front, &mut report);
    report.bar.finish();
    report.csv.flush().map_err(|e| Error::file(&csv_path, e))?;
    #[cfg(feature = "rerun")]
    if let Some(rec) = report.rerun.take() {
        rec.flush_blocking()
            .map_err(|e| Error::msg(format!("the Rerun recording did not finish: {e}")))?;
    }
    let seconds = training.elapsed().as_secs_f64();

    let mut training_record = serde_json::to_value(&config).expect("the config serialises");
    training_record["steps"] = trainer.steps().into();
    training_record["frames"] = frames.len().into();
    training_record["stride"] = spec.stride.into();
    training_record["resampled_labels"] = serde_json::to_value(spec.resample).expect("serialises");
    training_record["backend"] = args.backend.clone().into();
    training_record["init"] = args.init.as_ref().map(|d| d.display().to_string()).into();
    training_record["seconds"] = seconds.round().into();
    let model = SegmentModel {
        card: ModelCard::new(
            trainer.net_config(),
            front.view,
            &classes,
            training_record,
            args.data.iter().map(|p| log_name(p)).collect(),
        ),
        net: trainer.net,
        device,
        packed: None,
    };
    model.save(&args.out)?;
    println!(
        "wrote {}: {} steps over {} frames in {:.0} s ({:.2} steps/s; frames prepared in {prepared:.0} s)",
        args.out.display(),
        model.card.training["steps"],
        frames.len(),
        seconds,
        model.card.training["steps"].as_f64().unwrap_or(0.0) / seconds.max(1e-9)
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use lidarflow::learn::shared_clicks::{ShareClicks, ShareFrom};

    #[test]
    fn a_config_overlays_the_defaults_and_refuses_unknown_keys() {
        let c = overlay_config(serde_json::json!({"share_clicks": "off", "weights": {"wsl": 0.0}})).unwrap();
        assert_eq!(c.share_clicks, ShareClicks::Off);
        assert_eq!(c.weights.wsl, 0.0);
        assert_eq!(c.weights.att, TrainConfig::default().weights.att);
        assert_eq!(TrainConfig::default().share_clicks, ShareClicks::Pseudo);
        assert_eq!(TrainConfig::default().share_from, ShareFrom::Log);

        let e = overlay_config(serde_json::json!({"share_click": "off"})).unwrap_err();
        assert!(e.starts_with("no training setting `share_click` (known here: "), "{e}");
        assert!(e.contains("share_clicks"), "{e}");
        let e = overlay_config(serde_json::json!({"weights": {"wls": 0.0}})).unwrap_err();
        assert!(e.starts_with("no training setting `weights.wls`"), "{e}");
        let e = overlay_config(serde_json::json!({"share_clicks": "some"})).unwrap_err();
        assert!(e.starts_with("not a training config: "), "{e}");

        let c = overlay_config(serde_json::json!({"share_from": "trained"})).unwrap();
        assert_eq!(c.share_from, ShareFrom::Trained);
        assert_eq!(
            overlay_config(serde_json::json!({"share_from": "log"}))
                .unwrap()
                .share_from,
            ShareFrom::Log
        );
        let e = overlay_config(serde_json::json!({"share_from": "all"})).unwrap_err();
        assert!(
            e.starts_with("not a training config: ") && e.contains("unknown variant `all`"),
            "{e}"
        );
    }

    #[test]
    fn every_shipped_config_reads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/configs");
        let mut read = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            read_config(Some(&path)).unwrap_or_else(|e| panic!("{e}"));
            read += 1;
        }
        assert!(read >= 3, "{read} configs in {}", dir.display());
        // Each single-setting config equals the defaults but for its one setting.
        let single = [
            (
                "no-share.json",
                TrainConfig {
                    share_clicks: ShareClicks::Off,
                    ..TrainConfig::default()
                },
            ),
            (
                "share-trained.json",
                TrainConfig {
                    share_from: ShareFrom::Trained,
                    ..TrainConfig::default()
                },
            ),
        ];
        for (file, expected) in single {
            assert_eq!(read_config(Some(&dir.join(file))).unwrap(), expected, "{file}");
        }
    }
}
