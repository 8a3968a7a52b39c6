//! `lidarflow inspect FILE.mcap`: what a log holds, and what its point clouds look like.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use mcap::Message;

use super::cloud::CloudFormat;
use super::mcap_feed::{read_summary, Feed};
use crate::error::{Error, Result};

#[derive(Default)]
struct ChannelStats {
    topic: String,
    schema: String,
    encoding: String,
    count: u64,
    first: u64,
    last: u64,
    sample: Option<Message<'static>>,
}

fn seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

fn range(values: &[f32]) -> String {
    let (lo, hi) = values.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    if values.is_empty() {
        "[]".into()
    } else {
        format!("[{lo:.3}, {hi:.3}]")
    }
}

/// A text report of the file: channels with schema, encoding, message count
/// and time range; for point-cloud topics, the first message's fields, point
/// counts and coordinate ranges. A damaged file is reported up to the damage.
pub fn inspect(path: &Path) -> Result<String> {
    let mut file = std::fs::File::open(path).map_err(|e| Error::file(path, e))?;
    let summary = read_summary(&mut file).ok().flatten();
    let mut feed = Feed::open(path, None, 0, u64::MAX)?;
    let mut channels: BTreeMap<u16, ChannelStats> = BTreeMap::new();
    let mut damage = None;
    loop {
        match feed.next(path) {
            Ok(Some(m)) => {
                let c = channels.entry(m.channel.id).or_insert_with(|| ChannelStats {
                    topic: m.channel.topic.clone(),
                    schema: m.channel.schema.as_ref().map_or(String::new(), |s| s.name.clone()),
                    encoding: m.channel.message_encoding.clone(),
                    first: m.log_time,
                    ..Default::default()
                });
                c.count += 1;
                c.first = c.first.min(m.log_time);
                c.last = c.last.max(m.log_time);
                if c.sample.is_none() && CloudFormat::is_cloud_schema(&c.schema) {
                    c.sample = Some(m);
                }
            }
            Ok(None) => break,
            Err(e) => {
                damage = Some(e);
                break;
            }
        }
    }
    let mut out = String::new();
    let total: u64 = channels.values().map(|c| c.count).sum();
    let start = channels.values().map(|c| c.first).min().unwrap_or(0);
    let end = channels.values().map(|c| c.last).max().unwrap_or(0);
    let _ = writeln!(out, "{}", path.display());
    let chunks = summary.as_ref().map_or(String::from("no summary (streamed)"), |s| {
        let mut kinds: Vec<&str> = s
            .chunk_indexes
            .iter()
            .map(|c| {
                if c.compression.is_empty() {
                    "none"
                } else {
                    c.compression.as_str()
                }
            })
            .collect();
        kinds.sort_unstable();
        kinds.dedup();
        format!("summary, {} chunks ({})", s.chunk_indexes.len(), kinds.join(", "))
    });
    let _ = writeln!(
        out,
        "  {total} messages, log time {} .. {} ({:.3} s), {chunks}",
        seconds(start),
        seconds(end),
        end.saturating_sub(start) as f64 / 1e9
    );
    let _ = writeln!(
        out,
        "\n  {:<32} {:<36} {:<9} {:>8}  {:<21} {:<21}",
        "topic", "schema", "encoding", "messages", "first", "last"
    );
    for c in channels.values() {
        let _ = writeln!(
            out,
            "  {:<32} {:<36} {:<9} {:>8}  {:<21} {:<21}",
            c.topic,
            c.schema,
            c.encoding,
            c.count,
            seconds(c.first),
            seconds(c.last)
        );
    }
    for c in channels.values() {
        let Some(m) = &c.sample else { continue };
        let _ = writeln!(out, "\n  {} (first message):", c.topic);
        let Some(format) = CloudFormat::detect(&c.schema, &c.encoding) else {
            let _ = writeln!(out, "    encoding '{}' is not read by lidarflow", c.encoding);
            continue;
        };
        match format.decode(&m.data, &[]) {
            Ok(msg) => {
                let fields: Vec<String> = msg
                    .fields
                    .iter()
                    .map(|f| format!("{}:{:?}@{}", f.name, f.scalar, f.offset))
                    .collect();
                let p = &msg.cloud.points;
                let _ = writeln!(out, "    frame '{}', stamp {}", msg.frame_id, seconds(msg.stamp_ns));
                let _ = writeln!(out, "    fields {}", fields.join(" "));
                let _ = writeln!(out, "    {} points, {} finite", msg.cloud.layout.input_points, p.len());
                let _ = writeln!(
                    out,
                    "    x {}  y {}  z {}  intensity {}",
                    range(&p.x),
                    range(&p.y),
                    range(&p.z),
                    range(&p.intensity)
                );
            }
            Err(e) => {
                let _ = writeln!(out, "    cannot decode: {e}");
            }
        }
    }
    if let Some(e) = damage {
        let _ = writeln!(out, "\n  warning: {e}");
    }
    Ok(out)
}
