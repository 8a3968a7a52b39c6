//! The `lidarflow` command line: run pipelines, list operators, train, benchmark.

mod train;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::bench;
use lidarflow::error::{Error, Result};
use lidarflow::pipeline::{self, BuildContext};
use lidarflow::runtime::{RunOptions, StopHandle};

/// Streaming LiDAR segmentation and detection from weak labels, over MCAP, Zenoh and Rerun.
#[derive(Debug, Parser)]
#[command(name = "lidarflow", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a pipeline file until its sources end, an error, or Ctrl-C.
    ///
    /// Ctrl-C (or SIGTERM) stops the sources, drains the frames in flight and
    /// finishes every output file; a second Ctrl-C exits at once. A metrics
    /// table is printed at the end. Exit code 0 on success, 1 on an error,
    /// 130 when interrupted.
    Run {
        /// The pipeline file (TOML), e.g. pipelines/demo.toml.
        pipeline: PathBuf,
        /// Override a node parameter: `--set node.key=value` (repeatable),
        /// e.g. `--set source.path=log.mcap --set sink.path=out.mcap`.
        #[arg(long = "set", value_name = "NODE.KEY=VALUE")]
        sets: Vec<String>,
        /// Also write the metrics as JSON to this file.
        #[arg(long, value_name = "FILE")]
        metrics: Option<PathBuf>,
        /// Never show a progress bar.
        #[arg(long)]
        no_progress: bool,
        /// Print a one-line status on stderr this often (`5s`, `500ms`; `off`
        /// for never): frames in/out per node, drops, median time. Default: every
        /// 5 s for a live source (Zenoh, a collector) when stderr is a terminal.
        #[arg(long, value_name = "INTERVAL", value_parser = parse_status_interval)]
        status: Option<StatusInterval>,
    },
    /// List every operator with its parameters, defaults and docs.
    Ops,
    /// Print the JSON Schema of pipeline files (kept in data_schema/pipeline.schema.json).
    Schema,
    /// Check a pipeline file against the operator registry without running it.
    Check {
        /// The pipeline file.
        pipeline: PathBuf,
        /// Overrides, as for `run`.
        #[arg(long = "set", value_name = "NODE.KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Evaluate a pipeline's output against a drive log's truth: semantic
    /// (confusion, IoU per class, mIoU, accuracy), segments (purity), pseudo
    /// labels (coverage, precision) and instances (AP at mask IoU 0.5 and 0.25).
    ///
    /// Frames are paired by header stamp and frame id; frames on one side only
    /// are reported. Points whose truth is unlabelled (0) are ignored.
    Eval {
        /// The pipeline's output MCAP (an mcap-sink's file).
        #[arg(long, value_name = "OUT.mcap")]
        pred: PathBuf,
        /// The drive log with per-point truth (lidarflow simulate, convert kitti).
        #[arg(long, value_name = "LOG.mcap")]
        truth: PathBuf,
        /// Also write every figure as JSON to this file.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// The topic of the labelled clouds in the output.
        #[arg(long, default_value = "/lidarflow/labels")]
        labels_topic: String,
    },
    /// Show what an MCAP file holds: channels, schemas, counts, time ranges,
    /// and the fields, point counts and coordinate ranges of its point clouds.
    Inspect {
        /// The MCAP file.
        file: PathBuf,
    },
    /// Write a simulated drive log: a procedural street scanned by a spinning
    /// LiDAR, with per-point truth, boxes, weak labels and the ego pose.
    Simulate {
        /// Frames (10 Hz).
        #[arg(long, default_value_t = 100)]
        frames: u64,
        /// Seed of the scene and the sensor noise (same seed, same bytes).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The output MCAP file.
        #[arg(long)]
        out: PathBuf,
        /// Weak labels per frame: a count (20, 50, 100, 200) or a share (0.1%).
        #[arg(long, default_value = "20")]
        labels_per_frame: String,
        /// Sensor preset: hdl64, vlp32 or os128.
        #[arg(long, default_value = "hdl64", value_parser = ["hdl64", "vlp32", "os128"])]
        sensor: String,
    },
    /// Train the segmentation network on drive logs with weak labels (or, with
    /// --full, on their per-point truth): writes MODEL/model.bpk (weights),
    /// MODEL/model.json (shape, classes, settings, data) and MODEL/losses.csv
    /// (every loss per step).
    Train(train::TrainArgs),
    /// Convert a dataset into a drive log (MCAP).
    Convert {
        #[command(subcommand)]
        what: ConvertCommand,
    },
    /// Measure lidarflow against a peer in the same run.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Debug, Subcommand)]
enum ConvertCommand {
    /// KITTI velodyne sweeps (object benchmark, raw drive, odometry/SemanticKITTI
    /// sequence, or a folder of .bin files) with label_2 boxes and SemanticKITTI labels.
    Kitti {
        /// The dataset folder.
        dir: PathBuf,
        /// The output MCAP file.
        #[arg(long)]
        out: PathBuf,
        /// Weak labels per frame sampled from SemanticKITTI labels: a count or a share (0.1%).
        #[arg(long, default_value = "20")]
        labels_per_frame: String,
        /// Seed of the weak-label sampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Of a SemanticKITTI root, only these sequences (default: every one, a
        /// log each: OUT-NN.mcap when there are several).
        #[arg(long, value_delimiter = ',', value_name = "NN,NN")]
        sequences: Option<Vec<String>>,
    },
    /// Waymo Open Dataset segments (.tfrecord of waymo.open_dataset.Frame) to
    /// drive logs under /waymo: merged LiDAR points in the vehicle frame, 3D
    /// boxes, per-point labels where present, weak labels, the vehicle pose.
    Waymo {
        /// A .tfrecord segment, or a folder: every .tfrecord in it, a log each (OUT-SEGMENT.mcap).
        input: PathBuf,
        /// The output MCAP file.
        #[arg(long)]
        out: PathBuf,
        /// The LiDARs to merge.
        #[arg(long, default_value = "TOP,FRONT,SIDE_LEFT,SIDE_RIGHT,REAR")]
        lidars: String,
        /// Only the strongest return (by default both).
        #[arg(long)]
        first_return_only: bool,
        /// Weak labels per frame sampled from the per-point labels (frames that have them).
        #[arg(long, default_value = "20")]
        labels_per_frame: String,
        /// Seed of the weak-label sampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// One Zenoh hop of a 125k-point cloud on loopback, encode and decode included.
    #[cfg(feature = "zenoh")]
    Zenoh {
        /// A KITTI velodyne .bin sweep (default: a synthetic cloud of 125,635 points).
        kitti: Option<PathBuf>,
        /// Messages measured.
        #[arg(long, default_value_t = 200)]
        runs: usize,
        /// Zenoh's shared memory off on both sides (and in the Python peer): every payload through the socket.
        #[arg(long)]
        no_shm: bool,
    },
    /// Frames/s of the distributed pipeline (1 source, N workers, 1 collector as
    /// processes on loopback) against the same stages in one process.
    #[cfg(feature = "zenoh")]
    Distributed {
        /// Frames of the simulated drive.
        #[arg(long, default_value_t = 40)]
        frames: u64,
        /// Worker counts to measure.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        workers: Vec<usize>,
        /// Simulated sensor preset.
        #[arg(long, default_value = "hdl64", value_parser = ["hdl64", "vlp32", "os128"])]
        sensor: String,
    },
    /// Region-expansion quality (purity, pseudo-label coverage and precision) on simulated frames.
    Expand {
        /// Simulated frames.
        #[arg(long, default_value_t = 20)]
        frames: u64,
        /// Weak labels per frame.
        #[arg(long, default_value_t = 20)]
        labels: usize,
        /// Also sweep γ, σ and k (for tuning the outdoor profile).
        #[arg(long)]
        grid: bool,
    },
    /// Merge quality (segments, purity, pseudo-label coverage and precision before and
    /// after) and ms per frame, on simulated seeds never tuned on, real off-road frames
    /// and KITTI sweeps.
    Merge {
        /// Simulated frames per row.
        #[arg(long, default_value_t = 20)]
        frames: usize,
        /// Weak labels per frame (one row each).
        #[arg(long, value_delimiter = ',', default_value = "20,50,100,200")]
        labels: Vec<usize>,
        /// Sweep terms and thresholds on the tuning seeds and sequences instead.
        #[arg(long)]
        tune: bool,
        /// The off-road data's `sequences/` folder (SemanticKITTI layout).
        #[arg(long, value_name = "DIR")]
        offroad: Option<PathBuf>,
        /// KITTI velodyne .bin sweeps.
        #[arg(long, value_name = "FILE")]
        kitti: Vec<PathBuf>,
    },
    /// A whole pipeline file (every stage of `pipelines/replay.toml` by
    /// default): frames/s on a simulated HDL-64 drive (or the logs given) and
    /// on KITTI sweeps, the per-stage table and the cores kept busy, against
    /// the sensor's 10 Hz.
    Pipeline {
        /// Drive logs to run it on (default: a simulated HDL-64 drive, seed 300).
        #[arg(value_name = "LOG.mcap")]
        logs: Vec<PathBuf>,
        /// The pipeline file: `source` reads an MCAP log, `sink` writes one.
        #[arg(long, default_value = "pipelines/replay.toml")]
        pipeline: PathBuf,
        /// Frames of the simulated drive and of the KITTI drive.
        #[arg(long, default_value_t = 40)]
        frames: u64,
        /// KITTI velodyne .bin sweeps, in turn, as a drive of `--frames` frames.
        #[arg(long, value_name = "FILE")]
        kitti: Vec<PathBuf>,
    },
    /// `convert waymo`: frames per second on simulated full-size frames (five
    /// LiDARs, ~180k points), against the sensor's 10 Hz.
    Waymo {
        /// Frames to convert.
        #[arg(long, default_value_t = 40)]
        frames: usize,
    },
    /// Instances and fitted boxes: ms per frame and box AP on held-out simulated
    /// drives, against the axis-aligned fit.
    Detect {
        /// Simulated frames.
        #[arg(long, default_value_t = 20)]
        frames: usize,
        /// A model with the detection head: also detect over its classes and
        /// votes (fitted, learned and both boxes).
        #[arg(long)]
        model: Option<PathBuf>,
    },
    /// Segmentation network: inference ms per frame on the Flex and NdArray
    /// backends (image, network, labels to points) and training steps per second.
    Segment {
        /// A KITTI velodyne .bin sweep (default: a simulated HDL-64 frame).
        kitti: Option<PathBuf>,
        /// A model directory (default: fresh weights of the shipped shape).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Inference runs per backend (median reported).
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// Training steps timed on Flex (a third of them on NdArray).
        #[arg(long, default_value_t = 6)]
        steps: usize,
        /// Drive logs on which to measure pseudo labels with and without M_seg (needs --model).
        #[arg(long, value_name = "LOG")]
        pseudo: Vec<PathBuf>,
        /// Every n-th frame of the --pseudo logs.
        #[arg(long, default_value_t = 4)]
        stride: usize,
    },
    /// Simulator frames/s on 1 and 2 threads; the grid against testing every primitive.
    Sim {
        /// Frames per configuration.
        #[arg(long, default_value_t = 20)]
        frames: u64,
    },
    /// Decode/encode throughput per encoding, and a replay against a plain copy with the mcap crate.
    Mcap {
        /// A KITTI velodyne .bin sweep (default: a synthetic cloud of 125,635 points).
        kitti: Option<PathBuf>,
        /// Repetitions per measurement (median reported).
        #[arg(long, default_value_t = 20)]
        repeats: usize,
        /// Frames in the replay log.
        #[arg(long, default_value_t = 100)]
        frames: usize,
        /// Chunk compression of the log and both copies.
        #[arg(long, default_value = "zstd", value_parser = ["zstd", "lz4", "none"])]
        compression: String,
    },
    /// The runtime's cost per frame per hop: N no-op stages against a plain loop.
    Runtime {
        /// Frames per run.
        #[arg(long, default_value_t = 2000)]
        frames: u64,
        /// Points per frame.
        #[arg(long, default_value_t = 125_000)]
        points: usize,
        /// No-op stages.
        #[arg(long, default_value_t = 5)]
        stages: usize,
        /// Runs per configuration (median reported).
        #[arg(long, default_value_t = 5)]
        runs: usize,
    },
}

/// Set up logging to stderr; `RUST_LOG` overrides the default `info`.
fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    match execute(cli.command) {
        Ok(code) => code,
        Err(e) => {
            // Our errors already fold their source into their own message (`node 'x' failed on
            // frame 3: …`), so a cause is printed only when it says something not yet said.
            let mut said = e.to_string();
            eprintln!("error: {said}");
            let mut source = std::error::Error::source(&e);
            while let Some(s) = source {
                let cause = s.to_string();
                if !said.contains(&cause) {
                    eprintln!("  caused by: {cause}");
                    said.push_str(&cause);
                }
                source = s.source();
            }
            ExitCode::FAILURE
        }
    }
}

fn execute(command: Command) -> Result<ExitCode> {
    match command {
        Command::Run {
            pipeline,
            sets,
            metrics,
            no_progress,
            status,
        } => run(&pipeline, &sets, metrics, !no_progress, status),
        Command::Ops => {
            print!("{}", pipeline::describe_ops());
            Ok(ExitCode::SUCCESS)
        }
        Command::Schema => {
            print!("{}", pipeline::pipeline_schema());
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { pipeline, sets } => {
            let mut file = pipeline::PipelineFile::load(&pipeline)?;
            for s in &sets {
                file.set(s)?;
            }
            let resolved = file.resolve()?;
            println!("{}: ok, {} nodes", pipeline.display(), resolved.nodes.len());
            Ok(ExitCode::SUCCESS)
        }
        Command::Simulate {
            frames,
            seed,
            out,
            labels_per_frame,
            sensor,
        } => {
            let classes = std::sync::Arc::new(lidarflow::ClassTable::default());
            let config = lidarflow::sim::SimConfig {
                seed,
                frames: frames.max(1),
                sensor: lidarflow::sim::Sensor::preset(&sensor).expect("clap checked the preset"),
                labels: lidarflow::weak_labels::LabelCount::parse(&labels_per_frame)?,
                ..Default::default()
            };
            let mut pipeline = lidarflow::Pipeline::new("simulate");
            pipeline.source("source", lidarflow::ops::SimSource::new(config, &classes, 0.0));
            pipeline.sink(
                "sink",
                "source",
                lidarflow::io::drive_log::DriveLogWriter::create(&out, "/sim", classes)?,
            );
            finish_run(pipeline, None, true, None)
        }
        Command::Train(args) => {
            train::run(&args)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Convert {
            what:
                ConvertCommand::Kitti {
                    dir,
                    out,
                    labels_per_frame,
                    seed,
                    sequences,
                },
        } => {
            let labels = lidarflow::weak_labels::LabelCount::parse(&labels_per_frame)?;
            let logs = lidarflow::convert::kitti::convert_all(&dir, &out, labels, seed, sequences.as_deref())?;
            for (path, report) in logs {
                println!(
                    "wrote {}: {} frames ({} with boxes, {} with point labels, {} warnings)",
                    path.display(),
                    report.frames,
                    report.with_boxes,
                    report.with_labels,
                    report.warnings.len()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Convert {
            what:
                ConvertCommand::Waymo {
                    input,
                    out,
                    lidars,
                    first_return_only,
                    labels_per_frame,
                    seed,
                },
        } => {
            let options = lidarflow::convert::waymo::WaymoOptions {
                lidars: lidarflow::convert::waymo::parse_lidars(&lidars)?,
                second_return: !first_return_only,
                labels: lidarflow::weak_labels::LabelCount::parse(&labels_per_frame)?,
                seed,
            };
            let segments = lidarflow::convert::waymo::segments_in(&input)?;
            let bar = indicatif::ProgressBar::new(segments.len() as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} segments {msg}")
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            for segment in &segments {
                let name = segment.file_stem().unwrap_or_default().to_string_lossy();
                let target = lidarflow::convert::part_log(&out, &name, segments.len() > 1);
                let mut frames = 0u64;
                let report = lidarflow::convert::waymo::convert_segment(segment, &target, &options, || {
                    frames += 1;
                    bar.set_message(format!("({frames} frames of {})", segment.display()));
                })?;
                bar.inc(1);
                bar.suspend(|| {
                    println!(
                        "wrote {}: {} frames ({} with boxes, {} with point labels)",
                        target.display(),
                        report.frames,
                        report.with_boxes,
                        report.with_labels
                    )
                });
            }
            bar.finish_and_clear();
            Ok(ExitCode::SUCCESS)
        }
        Command::Eval {
            pred,
            truth,
            json,
            labels_topic,
        } => {
            let report =
                lidarflow::eval::evaluate_logs(&pred, &truth, &labels_topic, &lidarflow::ClassTable::default())?;
            print!("{}", report.table());
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&report).expect("the report serialises");
                std::fs::write(&path, text + "\n").map_err(|e| Error::file(&path, e))?;
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Inspect { file } => {
            print!("{}", lidarflow::io::inspect::inspect(&file)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench { what } => match what {
            #[cfg(feature = "zenoh")]
            BenchCommand::Zenoh { kitti, runs, no_shm } => {
                let cloud = match kitti {
                    Some(p) => lidarflow::convert::kitti::read_velodyne(&p)?,
                    None => lidarflow::ops::synthetic_cloud(125_635, 7),
                };
                let frame = lidarflow::Frame::new(0, 0, "velo_link", cloud);
                print!("{}", bench::zenoh::run(frame, runs.max(1), !no_shm)?);
                Ok(ExitCode::SUCCESS)
            }
            #[cfg(feature = "zenoh")]
            BenchCommand::Distributed {
                frames,
                workers,
                sensor,
            } => {
                let b = bench::distributed::DistributedBench {
                    frames: frames.max(1),
                    workers,
                    sensor,
                };
                print!("{}", bench::distributed::run(&b)?);
                Ok(ExitCode::SUCCESS)
            }
            BenchCommand::Expand { frames, labels, grid } => {
                print!("{}", bench::expand::run(frames.max(1), labels, grid)?);
                Ok(ExitCode::SUCCESS)
            }
            BenchCommand::Pipeline {
                logs,
                pipeline,
                frames,
                kitti,
            } => {
                let b = bench::pipeline::PipelineBench {
                    pipeline,
                    logs,
                    frames: frames.max(1),
                    kitti,
                };
                print!("{}", bench::pipeline::run(&b)?);
                Ok(ExitCode::SUCCESS)
            }
            BenchCommand::Waymo { frames } => {
                print!("{}", bench::waymo::run(frames.max(1))?.report());
                Ok(ExitCode::SUCCESS)
            }
            BenchCommand::Detect { frames, model } => {
                print!("{}", bench::detect::run(frames.max(1), model.as_deref())?);
                Ok(ExitCode::SUCCESS)
            }
            BenchCommand::Merge {
                frames,
                labels,
                tune,
                offroad,
                kitti,
            } => {
                let b = bench::merge::MergeBench {
                    frames: frames.max(1),
                    labels,
                    tune,
                    offroad,
                    kitti,
                };
                print!("{}", bench::merge::run(&b)?);
                Ok(ExitCode::SUCCESS)
            }
            BenchCommand::Segment {
                kitti,
                model,
                runs,
                steps,
                pseudo,
                stride,
            } => {
                print!(
                    "{}",
                    bench::segment::run(&bench::segment::SegmentBench {
                        kitti,
                        model,
                        runs: runs.max(1),
                        steps,
                        pseudo,
                        stride,
                    })?
                );
                Ok(ExitCode::SUCCESS)
            }
            BenchCommand::Sim { frames } => {
                print!("{}", bench::sim::run(frames.max(1))?);
                Ok(ExitCode::SUCCESS)
            }
            BenchCommand::Mcap {
                kitti,
                repeats,
                frames,
                compression,
            } => {
                let compression = match compression.as_str() {
                    "zstd" => Some(mcap::Compression::Zstd),
                    "lz4" => Some(mcap::Compression::Lz4),
                    _ => None,
                };
                let b = bench::mcap::McapBench {
                    kitti,
                    repeats: repeats.max(1),
                    frames: frames.max(1),
                    compression,
                };
                print!("{}", bench::mcap::run(&b)?);
                Ok(ExitCode::SUCCESS)
            }
            BenchCommand::Runtime {
                frames,
                points,
                stages,
                runs,
            } => {
                if stages == 0 || runs == 0 || frames == 0 {
                    return Err(Error::msg("--frames, --stages and --runs must be at least 1"));
                }
                let figures = bench::runtime::run(bench::runtime::RuntimeBench {
                    frames,
                    points,
                    stages,
                    runs,
                })?;
                print!("{}", figures.report());
                Ok(ExitCode::SUCCESS)
            }
        },
    }
}

fn run(
    path: &std::path::Path,
    sets: &[String],
    metrics: Option<PathBuf>,
    progress: bool,
    status: Option<StatusInterval>,
) -> Result<ExitCode> {
    let ctx = BuildContext::default();
    let pipeline = pipeline::load(path, sets, &ctx)?;
    tracing::info!("running pipeline '{}' from {}", pipeline.name(), path.display());
    finish_run(pipeline, metrics, progress, status)
}

/// `--status`: an interval, or `off`.
#[derive(Debug, Clone, Copy)]
enum StatusInterval {
    Every(std::time::Duration),
    Off,
}

fn parse_status_interval(text: &str) -> std::result::Result<StatusInterval, String> {
    if text == "off" {
        return Ok(StatusInterval::Off);
    }
    let (number, unit) = match text.strip_suffix("ms") {
        Some(n) => (n, 1e-3),
        None => (text.strip_suffix('s').unwrap_or(text), 1.0),
    };
    match number.parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok(StatusInterval::Every(std::time::Duration::from_secs_f64(x * unit))),
        _ => Err(format!("'{text}': expected an interval such as 5s or 500ms, or off")),
    }
}

/// Run a built pipeline with Ctrl-C handling, print its metrics and outputs.
fn finish_run(
    pipeline: lidarflow::Pipeline,
    metrics: Option<PathBuf>,
    progress: bool,
    status: Option<StatusInterval>,
) -> Result<ExitCode> {
    let stop = StopHandle::new();
    stop.stop_on_signals()?;
    let terminal = std::io::stderr().is_terminal();
    let status = match status {
        Some(StatusInterval::Every(every)) => Some(every),
        Some(StatusInterval::Off) => None,
        // A live run shows it is alive; logs redirected to a file stay quiet unless asked.
        None => (terminal && pipeline.is_live()).then(|| std::time::Duration::from_secs(5)),
    };
    let options = RunOptions {
        stop,
        progress: progress && terminal,
        status,
    };
    let report = pipeline.run(&options)?;
    print!("{}", report.table());
    if let Some(file) = &metrics {
        std::fs::write(file, report.to_json()).map_err(|e| Error::file(file, e))?;
    }
    for out in &report.outputs {
        println!("wrote {}", out.display());
        if out.extension().is_some_and(|e| e == "rrd") {
            println!("  view it: rerun {}   (pip install rerun-sdk==0.36.3)", out.display());
        }
    }
    if let Some(e) = report.error {
        return Err(e);
    }
    if report.interrupted {
        eprintln!("interrupted: outputs finished");
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}
