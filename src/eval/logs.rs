//! `lidarflow eval`: a pipeline's output log against a drive log's truth.
//!
//! Frames are paired by header stamp and frame id (the sensor), not by log
//! time: an output written later, by another process, or from a replay at a
//! different rate still pairs. Frames on one side only are counted and named.
//! Points whose truth is unlabelled (class 0) are ignored, as in SemanticKITTI.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use serde::Serialize;

use super::boxes::{average_precision, recall_by_points, share_found, BoxFrame, Overlap, RecallBand};
use super::instances::{masks_from_ids, mean_ap, InstanceMask};
use super::{segment_purity, Confusion};
use crate::error::{Error, Result};
use crate::frame::{ClassTable, Frame};
use crate::io::mcap_reader::{McapReader, ReadOptions};

/// How the two files' frames paired.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Pairing {
    /// Labelled frames in the prediction file.
    pub predicted: usize,
    /// Frames with per-point truth in the truth file.
    pub truth: usize,
    /// Frames found in both.
    pub paired: usize,
    /// Header stamps (ns) of truth frames the prediction lacks.
    pub missing_in_prediction: Vec<u64>,
    /// Header stamps (ns) of predicted frames the truth lacks.
    pub missing_in_truth: Vec<u64>,
}

/// Semantic segmentation figures.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Semantic {
    /// Mean IoU over the classes present in the truth (the JSON key `miou`).
    pub miou: f64,
    /// Share of (non-ignored) points predicted right.
    pub accuracy: f64,
    /// IoU per class name, classes present in the truth.
    pub iou: BTreeMap<String, f64>,
    /// Recall, precision and the commonest confusions per class name, classes present in the truth.
    pub per_class: BTreeMap<String, ClassSemantic>,
    /// `confusion[truth][predicted]` over the class ids.
    pub confusion: Vec<Vec<u64>>,
    /// The class name of each row and column of `confusion`.
    pub confusion_classes: Vec<String>,
}

/// How one truth class was predicted.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct ClassSemantic {
    /// Points of the class in the truth (not ignored).
    pub points: u64,
    /// TP / (TP + FP + FN).
    pub iou: f64,
    /// Share of the class's points predicted as it.
    pub recall: f64,
    /// Share of the points predicted as the class that are it (`None` when none is).
    pub precision: Option<f64>,
    /// The classes its points were most often predicted as instead, with their share of its points.
    pub taken_for: Vec<(String, f64)>,
}

/// How many wrong classes a class's row in the report names.
const TAKEN_FOR: usize = 2;

/// Segment figures (when the prediction has segments).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Segments {
    /// Share of points whose segment's majority class is theirs.
    pub class_purity: f64,
    /// Share of points whose segment's majority truth instance is theirs.
    pub instance_purity: f64,
    /// Segments per frame (mean).
    pub per_frame: f64,
}

/// Pseudo-label figures of the `semantic` column (which holds the pseudo
/// labels until a network stage predicts classes).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct PseudoLabels {
    /// Share of (non-ignored) points with a label.
    pub coverage: f64,
    /// Share of those labelled right.
    pub precision: f64,
}

/// Instance figures: AP at mask IoU 0.5 and 0.25 (ScanNet-style).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Instances {
    /// Mean AP at IoU 0.5 over the classes with truth instances (`None` when there are none).
    pub ap50: Option<f64>,
    /// Mean AP at IoU 0.25.
    pub ap25: Option<f64>,
    /// AP at 0.5 per class name.
    pub ap50_per_class: BTreeMap<String, f64>,
    /// Predicted and truth instances counted.
    pub predicted: usize,
    /// Truth instances.
    pub truth: usize,
}

/// Box figures of one class.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct ClassBoxes {
    /// The class's KITTI IoU threshold (car 0.7, pedestrian and cyclist 0.5, others 0.5).
    pub kitti_threshold: f64,
    /// Bird's-eye AP at the KITTI threshold (R40).
    pub bev_ap_kitti: Option<f64>,
    /// 3D AP at the KITTI threshold.
    pub ap3d_kitti: Option<f64>,
    /// Bird's-eye AP at IoU 0.5.
    pub bev_ap50: Option<f64>,
    /// Bird's-eye AP at IoU 0.25.
    pub bev_ap25: Option<f64>,
    /// 3D AP at IoU 0.5.
    pub ap3d_50: Option<f64>,
    /// 3D AP at IoU 0.25.
    pub ap3d_25: Option<f64>,
    /// Share of the truth boxes found at bird's-eye IoU 0.5.
    pub bev_recall50: Option<f64>,
    /// The same, by the points inside the truth box (far objects have few).
    pub bev_recall50_by_points: Vec<RecallBand>,
    /// Truth boxes that count (at least 5 points, outside ignore regions).
    pub truth: usize,
    /// Predicted boxes.
    pub predicted: usize,
}

/// Every figure of one evaluation.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Report {
    /// The prediction file.
    pub prediction: String,
    /// The truth file.
    pub truth: String,
    /// How the frames paired.
    pub frames: Pairing,
    /// Points evaluated (truth not unlabelled).
    pub points: u64,
    /// Semantic segmentation.
    pub semantic: Semantic,
    /// Segments, when the prediction has them.
    pub segments: Option<Segments>,
    /// Pseudo labels.
    pub pseudo_labels: PseudoLabels,
    /// Instances.
    pub instances: Instances,
    /// Boxes per thing class with truth boxes (empty when the truth has none).
    pub boxes: BTreeMap<String, ClassBoxes>,
}

/// KITTI's IoU threshold for a class: car 0.7, everything else 0.5 (pedestrians, cyclists).
fn kitti_threshold(class: &str) -> f64 {
    if class == "car" {
        0.7
    } else {
        0.5
    }
}

/// Box figures of every thing class with truth boxes in `frames`.
pub fn box_figures(frames: &[BoxFrame], classes: &ClassTable) -> BTreeMap<String, ClassBoxes> {
    let mut out = BTreeMap::new();
    for info in (1..classes.len() as u16)
        .filter_map(|c| classes.get(c))
        .filter(|c| c.thing)
    {
        let c = info.id;
        let truth = frames
            .iter()
            .map(|f| {
                (0..f.truth.len())
                    .filter(|&i| f.truth[i].class == c && f.counts(i))
                    .count()
            })
            .sum::<usize>();
        if truth == 0 {
            continue;
        }
        let kitti = kitti_threshold(&info.name);
        // One matching gives the recall and its split by points.
        let by_points = recall_by_points(frames, c, Overlap::Bev, 0.5);
        out.insert(
            info.name.clone(),
            ClassBoxes {
                kitti_threshold: kitti,
                bev_ap_kitti: average_precision(frames, c, Overlap::Bev, kitti),
                ap3d_kitti: average_precision(frames, c, Overlap::ThreeD, kitti),
                bev_ap50: average_precision(frames, c, Overlap::Bev, 0.5),
                bev_ap25: average_precision(frames, c, Overlap::Bev, 0.25),
                ap3d_50: average_precision(frames, c, Overlap::ThreeD, 0.5),
                ap3d_25: average_precision(frames, c, Overlap::ThreeD, 0.25),
                bev_recall50: share_found(&by_points),
                bev_recall50_by_points: by_points,
                truth,
                predicted: frames
                    .iter()
                    .flat_map(|f| &f.predicted)
                    .filter(|b| b.class == c)
                    .count(),
            },
        );
    }
    out
}

fn read_all(reader: &mut McapReader) -> Result<Vec<Frame>> {
    let mut frames = Vec::new();
    while let Some(f) = reader.next_frame()? {
        frames.push(f);
    }
    Ok(frames)
}

/// Evaluate the labels on `labels_topic` of `prediction` against the truth in `truth`.
pub fn evaluate_logs(prediction: &Path, truth: &Path, labels_topic: &str, classes: &ClassTable) -> Result<Report> {
    let options = ReadOptions {
        topics: vec![labels_topic.to_string()],
        ..ReadOptions::default()
    };
    let mut reader = McapReader::open(prediction, options).map_err(|e| {
        Error::Decode(format!(
            "{}: no lidarflow labels to evaluate (topic '{labels_topic}'; is it an mcap-sink output?): {e}",
            prediction.display()
        ))
    })?;
    let predicted = read_all(&mut reader)?;
    let truth_frames: Vec<Frame> = McapReader::open(truth, ReadOptions::default())
        .and_then(|mut r| read_all(&mut r))
        .map_err(|e| Error::Decode(format!("{}: cannot read the truth frames: {e}", truth.display())))?
        .into_iter()
        .filter(|f| f.truth.as_ref().is_some_and(|t| t.semantic.is_some()))
        .collect();
    if truth_frames.is_empty() {
        return Err(Error::Decode(format!(
            "{}: no frame has per-point truth labels (a `…/truth/labels` topic, as `lidarflow simulate` and `convert kitti` write)",
            truth.display()
        )));
    }
    evaluate_frames(&predicted, &truth_frames, classes, prediction, truth)
}

/// Evaluate paired frames; `prediction` and `truth` name the files in messages.
pub fn evaluate_frames(
    predicted: &[Frame],
    truth_frames: &[Frame],
    classes: &ClassTable,
    prediction: &Path,
    truth: &Path,
) -> Result<Report> {
    let key = |f: &Frame| (f.stamp_ns, f.frame_id.clone());
    let truth_by_key: HashMap<(u64, String), &Frame> = truth_frames.iter().map(|f| (key(f), f)).collect();
    let predicted_keys: HashSet<(u64, String)> = predicted.iter().map(key).collect();
    let mut pairing = Pairing {
        predicted: predicted.len(),
        truth: truth_frames.len(),
        ..Pairing::default()
    };
    pairing.missing_in_prediction = truth_frames
        .iter()
        .filter(|f| !predicted_keys.contains(&key(f)))
        .map(|f| f.stamp_ns)
        .collect();
    let mut confusion = Confusion::new(classes.len());
    let (mut points, mut correct, mut labelled, mut labelled_right) = (0u64, 0u64, 0u64, 0u64);
    let (mut class_pure, mut instance_pure, mut segment_points, mut segments, mut segment_frames) =
        (0.0, 0.0, 0u64, 0usize, 0usize);
    let (mut masks_pred, mut masks_truth): (Vec<InstanceMask>, Vec<InstanceMask>) = (Vec::new(), Vec::new());
    let mut box_frames = Vec::new();
    for p in predicted {
        let Some(t) = truth_by_key.get(&key(p)) else {
            pairing.missing_in_truth.push(p.stamp_ns);
            continue;
        };
        let gt = t.truth.as_ref().expect("filtered to frames with truth");
        let truth_semantic = gt.semantic.as_ref().expect("filtered to frames with semantic truth");
        if p.len() != truth_semantic.len() {
            return Err(Error::Decode(format!(
                "{} vs {}: the frame stamped {} ({}) has {} predicted points but {} truth points",
                prediction.display(),
                truth.display(),
                p.stamp_ns,
                p.frame_id,
                p.len(),
                truth_semantic.len()
            )));
        }
        let frame_index = pairing.paired;
        pairing.paired += 1;
        let zeros16 = vec![0u16; p.len()];
        let zeros32 = vec![0u32; p.len()];
        let semantic = p.annotations.semantic.as_deref().unwrap_or(&zeros16);
        confusion.add(truth_semantic, semantic, 0);
        // Unlabelled truth is ignored everywhere.
        let kept: Vec<usize> = (0..p.len()).filter(|&i| truth_semantic[i] != 0).collect();
        let truth_kept: Vec<u16> = kept.iter().map(|&i| truth_semantic[i]).collect();
        let pred_kept: Vec<u16> = kept.iter().map(|&i| semantic[i]).collect();
        points += kept.len() as u64;
        correct += truth_kept.iter().zip(&pred_kept).filter(|(t, p)| t == p).count() as u64;
        labelled += pred_kept.iter().filter(|&&c| c != 0).count() as u64;
        labelled_right += truth_kept
            .iter()
            .zip(&pred_kept)
            .filter(|(t, p)| **p != 0 && t == p)
            .count() as u64;
        if let Some(segment) = p.annotations.segment.as_deref().filter(|s| s.iter().any(|&v| v != 0)) {
            let pure = segment_purity(segment, truth_semantic, gt.instance.as_deref().unwrap_or(&zeros32));
            class_pure += pure.class * pure.points as f64;
            instance_pure += pure.instance * pure.points as f64;
            segment_points += pure.points as u64;
            segments += segment.iter().filter(|&&s| s != 0).collect::<HashSet<_>>().len();
            segment_frames += 1;
        }
        let instance = p.annotations.instance.as_deref().unwrap_or(&zeros32);
        masks_pred.extend(masks_from_ids(frame_index, instance, semantic));
        if let Some(truth_instance) = gt.instance.as_deref() {
            masks_truth.extend(masks_from_ids(frame_index, truth_instance, truth_semantic));
        }
        box_frames.extend(BoxFrame::of(&p.annotations.boxes, t));
    }
    let name = |c: usize| classes.get(c as u16).map_or(c.to_string(), |i| i.name.clone());
    let present: Vec<usize> = (1..classes.len())
        .filter(|&c| confusion.counts[c].iter().sum::<u64>() > 0)
        .collect();
    let iou: BTreeMap<String, f64> = present
        .iter()
        .filter_map(|&c| confusion.iou(c).map(|v| (name(c), v)))
        .collect();
    let semantic_per_class: BTreeMap<String, ClassSemantic> = present
        .iter()
        .map(|&c| {
            let figures = ClassSemantic {
                points: confusion.counts[c].iter().sum(),
                iou: confusion.iou(c).unwrap_or(0.0),
                recall: confusion.recall(c).unwrap_or(0.0),
                precision: confusion.precision(c),
                taken_for: confusion
                    .taken_for(c, TAKEN_FOR)
                    .into_iter()
                    .map(|(p, share)| (name(p), share))
                    .collect(),
            };
            (name(c), figures)
        })
        .collect();
    let miou = if iou.is_empty() {
        0.0
    } else {
        iou.values().sum::<f64>() / iou.len() as f64
    };
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };
    let (ap50, ap50_per_class) = mean_ap(&masks_pred, &masks_truth, 0.5);
    let (ap25, _) = mean_ap(&masks_pred, &masks_truth, 0.25);
    Ok(Report {
        prediction: prediction.display().to_string(),
        truth: truth.display().to_string(),
        frames: pairing,
        points,
        semantic: Semantic {
            miou,
            accuracy: ratio(correct as f64, points as f64),
            iou,
            per_class: semantic_per_class,
            confusion: confusion.counts.clone(),
            confusion_classes: (0..classes.len()).map(name).collect(),
        },
        segments: (segment_frames > 0).then(|| Segments {
            class_purity: ratio(class_pure, segment_points as f64),
            instance_purity: ratio(instance_pure, segment_points as f64),
            per_frame: ratio(segments as f64, segment_frames as f64),
        }),
        pseudo_labels: PseudoLabels {
            coverage: ratio(labelled as f64, points as f64),
            precision: ratio(labelled_right as f64, labelled as f64),
        },
        instances: Instances {
            ap50,
            ap25,
            ap50_per_class: ap50_per_class.into_iter().map(|(c, v)| (name(c as usize), v)).collect(),
            predicted: masks_pred.len(),
            truth: masks_truth.len(),
        },
        boxes: box_figures(&box_frames, classes),
    })
}

/// The box rows of a table: one per class.
pub fn box_table(boxes: &BTreeMap<String, ClassBoxes>) -> String {
    let v = |v: Option<f64>| v.map_or("   n/a".to_string(), |v| format!("{v:>6.4}"));
    let mut out = format!(
        "  {:<14} {:>5} {:>5} {:>6} {:>10} {:>10} {:>8} {:>8} {:>8} {:>8} {:>9}\n",
        "class", "truth", "pred", "KITTI", "BEV AP", "3D AP", "BEV@0.5", "BEV@.25", "3D@0.5", "3D@.25", "BEV R@0.5"
    );
    for (class, b) in boxes {
        out += &format!(
            "  {:<14} {:>5} {:>5} {:>6.2} {:>10} {:>10} {:>8} {:>8} {:>8} {:>8} {:>9}\n",
            class,
            b.truth,
            b.predicted,
            b.kitti_threshold,
            v(b.bev_ap_kitti),
            v(b.ap3d_kitti),
            v(b.bev_ap50),
            v(b.bev_ap25),
            v(b.ap3d_50),
            v(b.ap3d_25),
            v(b.bev_recall50)
        );
    }
    out += "  BEV recall@0.5 by points in the truth box (found/truth):\n";
    for (class, b) in boxes {
        let bands: Vec<String> = b
            .bev_recall50_by_points
            .iter()
            .map(|band| {
                let range = band.max_points.map_or(format!("{}+", band.min_points), |max| {
                    format!("{}-{max}", band.min_points)
                });
                format!("{range} {}/{}", band.found, band.truth)
            })
            .collect();
        out += &format!("  {:<14} {}\n", class, bands.join(", "));
    }
    out
}

impl Report {
    /// The report as a table for the terminal.
    pub fn table(&self) -> String {
        let f = &self.frames;
        let mut out = format!(
            "frames: {} paired ({} predicted, {} with truth)\n",
            f.paired, f.predicted, f.truth
        );
        if !f.missing_in_prediction.is_empty() {
            out += &format!(
                "  missing in the prediction: {} (stamps {:?})\n",
                f.missing_in_prediction.len(),
                f.missing_in_prediction
            );
        }
        if !f.missing_in_truth.is_empty() {
            out += &format!(
                "  missing in the truth: {} (stamps {:?})\n",
                f.missing_in_truth.len(),
                f.missing_in_truth
            );
        }
        out += &format!(
            "points evaluated: {} (truth not unlabelled)\n\nsemantic: mIoU {:.4}, accuracy {:.4}\n",
            self.points, self.semantic.miou, self.semantic.accuracy
        );
        out += &format!(
            "  {:<16} {:>6} {:>6} {:>9} {:>10}  most often taken for\n",
            "class", "IoU", "recall", "precision", "points"
        );
        for (class, c) in &self.semantic.per_class {
            let precision = c.precision.map_or("n/a".to_string(), |p| format!("{p:.4}"));
            let taken: Vec<String> = c
                .taken_for
                .iter()
                .map(|(other, share)| format!("{other} {:.0} %", share * 100.0))
                .collect();
            out += &format!(
                "  {class:<16} {:>6.4} {:>6.4} {precision:>9} {:>10}  {}\n",
                c.iou,
                c.recall,
                c.points,
                taken.join(", ")
            );
        }
        if let Some(s) = &self.segments {
            out += &format!(
                "segments: {:.1} per frame, class purity {:.4}, instance purity {:.4}\n",
                s.per_frame, s.class_purity, s.instance_purity
            );
        }
        out += &format!(
            "pseudo labels: coverage {:.4}, precision {:.4}\n",
            self.pseudo_labels.coverage, self.pseudo_labels.precision
        );
        let ap = |v: Option<f64>| v.map_or("n/a (no truth instances)".to_string(), |v| format!("{v:.4}"));
        out += &format!(
            "instances: AP50 {}, AP25 {} ({} predicted, {} in the truth)\n",
            ap(self.instances.ap50),
            ap(self.instances.ap25),
            self.instances.predicted,
            self.instances.truth
        );
        if !self.boxes.is_empty() {
            out += "boxes (AP with 40 recall points; truth with >= 5 points, ignore regions left out):\n";
            out += &box_table(&self.boxes);
        }
        out
    }
}
