//! Frames made ready for training: the geometric front end and the merge run
//! once, the cloud laid out as the network's units (range-image pixels or
//! sub-cloud points) with its input features. The merge inputs are kept so
//! that the pseudo labels can be grown again with the cluster network's class
//! distributions (and, for the detection head, boxed again).

use std::path::{Path, PathBuf};

use crate::cluster::ExpandConfig;
use crate::detect::{fit_objects, DetectConfig};
use crate::error::{Error, Result};
use crate::frame::{Box3, ClassTable, Frame, PointCloud, WeakLabel};
use crate::geometry::GeometryConfig;
use crate::io::mcap_reader::{McapReader, ReadOptions};
use crate::merge::{MergeConfig, MergeInputs, Segmentation};
use crate::rng::Rng;
use crate::weak_labels::sample_weak_labels;

use super::backbone::{Layout, NetShape};
use super::range_image::{RangeView, NONE};
use super::range_net::RangeNetConfig;
use super::shared_clicks::{share_clicks, static_clicks, ShareClicks, ShareFrom};

/// The front end a training frame goes through, as in the pipelines.
#[derive(Debug, Clone)]
pub struct FrontEnd {
    /// Neighbour graph and normals.
    pub geometry: GeometryConfig,
    /// Region expansion.
    pub expand: ExpandConfig,
    /// Merging.
    pub merge: MergeConfig,
    /// The image layout (and, for every backbone, the input's intensity scale).
    pub view: RangeView,
    /// The network the frames are laid out for (its backbone decides the units).
    pub net: NetShape,
    /// Pseudo boxes for the detection head (`--task detect`): how the merged
    /// segments of pseudo-labelled thing classes are boxed. `None`: no boxes.
    pub detect: Option<DetectConfig>,
    /// The class table (which classes are things, their typical sizes).
    pub classes: ClassTable,
}

impl Default for FrontEnd {
    /// The outdoor profiles of `pipelines/replay.toml`, an HDL-64 image, no boxes.
    fn default() -> Self {
        Self {
            geometry: GeometryConfig::default(),
            expand: ExpandConfig::OUTDOOR,
            merge: MergeConfig::outdoor(),
            view: RangeView::HDL64,
            net: NetShape::Range(RangeNetConfig::small(ClassTable::default().len() - 1)),
            detect: None,
            classes: ClassTable::default(),
        }
    }
}

/// Objects of a frame: an instance id per point (0 = none) and the boxes naming them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Objects {
    /// Instance id per point.
    pub instance: Vec<u32>,
    /// One box per instance (`Box3::instance`).
    pub boxes: Vec<Box3>,
}

/// One frame ready for training.
#[derive(Debug, Clone)]
pub struct TrainingFrame {
    /// Where it came from (`file#index`), for messages.
    pub origin: String,
    /// The working cloud.
    pub points: PointCloud,
    /// Unit normals per point.
    pub normals: Vec<[f32; 3]>,
    /// Curvature per point.
    pub curvature: Vec<f32>,
    /// The cloud as the network's units.
    pub layout: Layout,
    /// Input features in the layout's order (see [`Layout::features`]).
    pub features: Vec<f32>,
    /// The clicks.
    pub weak: Vec<WeakLabel>,
    /// Per-point truth, when the log has it (`--full` trains on it; evaluation reads it).
    pub truth: Option<Vec<u16>>,
    /// Expansion cluster of each point (1-based).
    pub cluster: Vec<u32>,
    /// What the merge grows from.
    pub merge: MergeInputs,
    /// The current segmentation of the clusters.
    pub segmentation: Segmentation,
    /// The log's truth objects, when it has per-point instances (`--full --task detect` trains on them).
    pub truth_objects: Option<Objects>,
    /// Pseudo objects: boxes fitted to the merged segments the pseudo labels
    /// call a thing class (when the front end boxes them).
    pub pseudo_objects: Option<Objects>,
}

impl TrainingFrame {
    /// Run the front end on `frame` (which must carry weak labels unless `full`).
    pub fn prepare(mut frame: Frame, front: &FrontEnd, origin: String) -> Result<Self> {
        crate::geometry::annotate(&mut frame, front.geometry);
        crate::cluster::annotate(&mut frame, front.expand).map_err(|e| Error::msg(format!("{origin}: {e}")))?;
        let merge = MergeInputs::of_frame(&frame, &front.merge).map_err(|e| Error::msg(format!("{origin}: {e}")))?;
        let segmentation = merge.grow(&front.merge, None);
        let layout = front.net.lay_out(&front.view, &frame.points, frame.sensor_origin);
        let a = frame.annotations;
        let normals = a.normals.unwrap_or_default();
        let curvature = a.curvature.unwrap_or_default();
        let features = layout.features(&frame.points, Some(&normals), Some(&curvature));
        let truth_objects = frame.truth.as_ref().and_then(|t| {
            Some(Objects {
                instance: t.instance.clone()?,
                boxes: t.boxes.clone(),
            })
        });
        let mut out = Self {
            origin,
            truth: frame.truth.and_then(|t| t.semantic),
            points: frame.points,
            normals,
            curvature,
            layout,
            features,
            weak: frame.weak_labels,
            cluster: a.cluster.unwrap_or_default(),
            merge,
            segmentation,
            truth_objects,
            pseudo_objects: None,
        };
        out.fit_pseudo_boxes(front);
        Ok(out)
    }

    /// Fit the pseudo boxes again to the current segments (when `front` boxes them).
    fn fit_pseudo_boxes(&mut self, front: &FrontEnd) {
        let Some(detect) = &front.detect else {
            return;
        };
        let (instance, boxes) = fit_objects(
            &self.points,
            &self.pseudo_labels(),
            &self.segments(),
            None,
            detect,
            &front.classes,
        );
        self.pseudo_objects = Some(Objects { instance, boxes });
    }

    /// The pseudo label of each point: its segment's weak label, 0 where none.
    pub fn pseudo_labels(&self) -> Vec<u16> {
        self.cluster
            .iter()
            .map(|&c| {
                let s = self.segmentation.of_cluster[c as usize - 1];
                self.segmentation.labels[s as usize - 1]
            })
            .collect()
    }

    /// Segment of each point (1-based).
    pub fn segments(&self) -> Vec<u32> {
        self.cluster
            .iter()
            .map(|&c| self.segmentation.of_cluster[c as usize - 1])
            .collect()
    }

    /// Grow the segments again, M_seg reading `classes` with weight `a`; where
    /// `self_label` > 0, segments without a click take the class `classes`
    /// agree on with at least that probability
    /// ([`Segmentation::label_confident`](crate::merge::Segmentation::label_confident)).
    /// Box them again where `front` boxes them.
    pub fn regrow(&mut self, front: &FrontEnd, classes: &[Vec<f32>], a: f32, self_label: f32) {
        let mut config = front.merge.clone();
        config.similarity.semantic_weight = a;
        self.segmentation = self.merge.grow(&config, Some(classes));
        if self_label > 0.0 {
            self.segmentation
                .label_confident(&self.merge.stats, classes, self_label);
        }
        self.fit_pseudo_boxes(front);
    }

    /// Units holding a weak label, with its class: `(unit, class id)`.
    pub fn weak_units(&self) -> Vec<(usize, u16)> {
        self.weak
            .iter()
            .filter_map(|w| {
                let p = *self.layout.unit_of_point().get(w.point as usize)?;
                (p != NONE).then_some((p as usize, w.class))
            })
            .collect()
    }
}

/// Which frames of which logs to train on.
#[derive(Debug, Clone)]
pub struct DataSpec {
    /// Drive logs (MCAP) with weak labels, and per-point truth for `full`.
    pub logs: Vec<PathBuf>,
    /// Every `stride`-th frame of each log.
    pub stride: usize,
    /// Resample this many weak labels per frame from the truth (seeded), instead of the log's.
    pub resample: Option<usize>,
    /// Seed of the resampling.
    pub seed: u64,
    /// The frames will train on full truth: require it, not weak labels.
    pub full: bool,
    /// Share each log's static clicks among its training sweeps through their
    /// ego poses ([`super::shared_clicks`]), and how they are trained on.
    pub share_clicks: ShareClicks,
    /// Whether the sweeps the stride skips give their clicks to the shared ones.
    pub share_from: ShareFrom,
}

/// Read and prepare the frames of `spec`; `progress` hears of each frame prepared.
pub fn load(spec: &DataSpec, front: &FrontEnd, mut progress: impl FnMut(&str)) -> Result<Vec<TrainingFrame>> {
    let sharing = spec.share_clicks != ShareClicks::Off && !spec.full;
    let donating = sharing && spec.share_from == ShareFrom::Log;
    let mut out = Vec::new();
    for log in &spec.logs {
        let mut reader = McapReader::open(log, ReadOptions::default())?;
        let mut index = 0usize;
        let (mut frames, mut origins) = (Vec::new(), Vec::new());
        // Static clicks of the sweeps the stride skips, kept only as world spots.
        let mut donated = Vec::new();
        while let Some(frame) = reader.next_frame()? {
            index += 1;
            if !(index - 1).is_multiple_of(spec.stride.max(1)) {
                if donating {
                    donated.extend(static_clicks(&donor_labels(frame, spec), &front.classes));
                }
                continue;
            }
            let origin = format!("{}#{}", log.display(), index - 1);
            frames.push(with_labels(frame, spec, &origin)?);
            origins.push(origin);
        }
        if frames.is_empty() {
            return Err(Error::msg(format!(
                "{}: no point-cloud frame to train on",
                log.display()
            )));
        }
        // With `Pseudo`, the click terms are to see each sweep's own clicks, kept before sharing.
        let own: Option<Vec<Vec<WeakLabel>>> = (sharing && spec.share_clicks == ShareClicks::Pseudo)
            .then(|| frames.iter().map(|f| f.weak_labels.clone()).collect());
        if sharing {
            let shared = share_clicks(&mut frames, &donated, &front.classes);
            let given = if donating {
                format!(
                    ", with the {} static clicks of its {} untrained sweeps",
                    donated.len(),
                    index - frames.len()
                )
            } else {
                String::new()
            };
            tracing::info!(
                "{}: {} clicks shared between its {} training sweeps{given} ({} of {} on points with truth of \
                 their class)",
                log.display(),
                shared.added,
                frames.len(),
                shared.right,
                shared.with_truth
            );
        }
        let mut own = own.into_iter().flatten();
        for (frame, origin) in frames.into_iter().zip(origins) {
            let mut prepared = TrainingFrame::prepare(frame, front, origin.clone())?;
            if let Some(clicks) = own.next() {
                // The shared clicks have seeded the front end; the click terms see the sweep's own.
                prepared.weak = clicks;
            }
            out.push(prepared);
            progress(&origin);
        }
    }
    Ok(out)
}

/// The clicks a sweep the stride skips gives: the log's, or resampled as
/// [`with_labels`] does where asked and the sweep has truth (none otherwise:
/// a donor is optional, so it is not an error).
fn donor_labels(mut frame: Frame, spec: &DataSpec) -> Frame {
    if let Some(count) = spec.resample {
        let truth = frame.truth.as_ref().and_then(|t| t.semantic.as_ref());
        frame.weak_labels = match truth {
            Some(truth) => resampled(truth, count, spec.seed, frame.stamp_ns),
            None => Vec::new(),
        };
    }
    frame
}

/// Check and, if asked, resample the weak labels of a frame.
fn with_labels(mut frame: Frame, spec: &DataSpec, origin: &str) -> Result<Frame> {
    let truth = frame.truth.as_ref().and_then(|t| t.semantic.as_ref());
    if spec.full && truth.is_none() {
        return Err(Error::msg(format!(
            "{origin}: --full trains on per-point truth and this frame has none (a `…/truth/labels` topic)"
        )));
    }
    if let Some(count) = spec.resample {
        let Some(truth) = truth else {
            return Err(Error::msg(format!(
                "{origin}: --labels resamples weak labels from per-point truth and this frame has none"
            )));
        };
        frame.weak_labels = resampled(truth, count, spec.seed, frame.stamp_ns);
    }
    if !spec.full && frame.weak_labels.is_empty() {
        return Err(Error::msg(format!(
            "{origin}: no weak labels (a `…/weak_labels` topic, as `lidarflow simulate --labels N` and \
             `convert kitti --labels N` write; or pass --labels N to sample them from the truth)"
        )));
    }
    Ok(frame)
}

/// `count` weak labels drawn from `truth`, seeded by the run and the sweep's stamp.
fn resampled(truth: &[u16], count: usize, seed: u64, stamp_ns: u64) -> Vec<WeakLabel> {
    sample_weak_labels(truth, count, &mut Rng::new(seed ^ stamp_ns, 0x5eed))
}

/// Presence of each class among `labels` (ids, 0 ignored), as 0/1 over the
/// `classes` network classes (ids 1..=classes).
pub fn presence(labels: impl IntoIterator<Item = u16>, classes: usize) -> Vec<f32> {
    let mut out = vec![0f32; classes];
    for c in labels {
        if c > 0 && (c as usize) <= classes {
            out[c as usize - 1] = 1.0;
        }
    }
    out
}

/// The file part of an origin, for the model's record of what it was trained on.
pub fn log_name(path: &Path) -> String {
    path.file_name()
        .map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}
