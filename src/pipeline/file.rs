//! Pipeline files parsed: strict TOML with every setting located by file and
//! line (or `--set` argument), so every later error can say where it came from.
//!
//! ```toml
//! [pipeline]
//! name = "demo"
//! queue = 4              # defaults for every node
//!
//! [zenoh]                # the process's Zenoh session (optional)
//! connect = ["tcp/127.0.0.1:7447"]
//!
//! [[node]]
//! id = "source"
//! op = "bench-source"
//! frames = 100
//!
//! [[node]]
//! id = "sink"
//! op = "null-sink"
//! inputs = ["source"]
//! ```

use std::path::Path;

use toml::de::{DeTable, DeValue};

use crate::error::{ConfigError, Error, Result};
use crate::ops::{ParamKind, Value};

/// Where a setting came from.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum At {
    /// A line of the file.
    Line(usize),
    /// A `--set` argument.
    Set(String),
}

#[derive(Debug, Clone, PartialEq)]
pub(super) enum Raw {
    /// Parsed from the file.
    Parsed(Value),
    /// Text from `--set`, typed once the operator's spec is known.
    Text(String),
}

#[derive(Debug, Clone, PartialEq)]
pub(super) struct Entry {
    pub(super) key: String,
    pub(super) at: At,
    pub(super) value: Raw,
}

#[derive(Debug, Clone, PartialEq)]
pub(super) struct Section {
    pub(super) line: usize,
    pub(super) entries: Vec<Entry>,
}

impl Section {
    pub(super) fn entry(&self, key: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.key == key)
    }

    fn set(&mut self, key: &str, at: At, value: Raw) {
        match self.entries.iter_mut().find(|e| e.key == key) {
            Some(e) => {
                e.at = at;
                e.value = value;
            }
            None => self.entries.push(Entry {
                key: key.into(),
                at,
                value,
            }),
        }
    }
}

/// A parsed pipeline file, with `--set` overrides applied, not yet checked
/// against the operator registry.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineFile {
    pub(super) origin: String,
    pub(super) pipeline: Section,
    /// The `[zenoh]` table: the process's session settings.
    pub(super) zenoh: Section,
    pub(super) nodes: Vec<Section>,
}

pub(super) fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

pub(super) fn convert(value: &DeValue<'_>) -> std::result::Result<Value, String> {
    Ok(match value {
        DeValue::String(s) => Value::Str(s.to_string()),
        DeValue::Integer(i) => Value::Int(
            i64::from_str_radix(i.as_str(), i.radix())
                .map_err(|_| format!("integer {} does not fit 64 bits", i.as_str()))?,
        ),
        DeValue::Float(f) => Value::Float(
            f.as_str()
                .replace('_', "")
                .parse()
                .map_err(|_| format!("bad float {}", f.as_str()))?,
        ),
        DeValue::Boolean(b) => Value::Bool(*b),
        DeValue::Datetime(_) => return Err("dates are not valid here".into()),
        DeValue::Array(items) => Value::Array(
            items
                .iter()
                .map(|v| convert(v.get_ref()))
                .collect::<std::result::Result<_, _>>()?,
        ),
        DeValue::Table(_) => return Err("a table is not valid here".into()),
    })
}

impl PipelineFile {
    /// Read and parse a pipeline file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::file(path, e))?;
        Ok(Self::parse(&text, &path.display().to_string())?)
    }

    /// Parse pipeline text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> std::result::Result<Self, ConfigError> {
        let err = |line: Option<usize>, key: Option<String>, message: String| ConfigError {
            origin: origin.into(),
            line,
            key,
            message,
        };
        let root = DeTable::parse(text).map_err(|e| {
            err(
                e.span().map(|s| line_of(text, s.start)),
                None,
                format!("invalid TOML: {}", e.message().trim()),
            )
        })?;
        let mut pipeline = Section {
            line: 1,
            entries: Vec::new(),
        };
        let mut zenoh = pipeline.clone();
        let mut nodes = Vec::new();
        let section =
            |table: &DeTable<'_>, what: &str, fallback_line: usize| -> std::result::Result<Section, ConfigError> {
                let mut entries = Vec::new();
                for (key, value) in table.iter() {
                    let line = line_of(text, key.span().start);
                    let v = convert(value.get_ref())
                        .map_err(|m| err(Some(line), Some(format!("{what}.{}", key.get_ref())), m))?;
                    entries.push(Entry {
                        key: key.get_ref().to_string(),
                        at: At::Line(line),
                        value: Raw::Parsed(v),
                    });
                }
                let line = entries
                    .iter()
                    .filter_map(|e| match e.at {
                        At::Line(l) => Some(l),
                        At::Set(_) => None,
                    })
                    .min()
                    .unwrap_or(fallback_line);
                Ok(Section { line, entries })
            };
        for (key, value) in root.get_ref().iter() {
            let line = line_of(text, key.span().start);
            match (key.get_ref().as_ref(), value.get_ref()) {
                ("pipeline", DeValue::Table(t)) => pipeline = section(t, "pipeline", line)?,
                ("zenoh", DeValue::Table(t)) => zenoh = section(t, "zenoh", line)?,
                ("node", DeValue::Array(items)) => {
                    for item in items.iter() {
                        let DeValue::Table(t) = item.get_ref() else {
                            return Err(err(
                                Some(line),
                                Some("node".into()),
                                "each node must be a [[node]] table".into(),
                            ));
                        };
                        let at = line_of(text, item.span().start);
                        let mut s = section(t, "node", at)?;
                        // A node's own line is the `[[node]]` header above its first key.
                        s.line = header_line(text, s.line);
                        nodes.push(s);
                    }
                }
                ("pipeline" | "zenoh" | "node", _) => {
                    return Err(err(
                        Some(line),
                        Some(key.get_ref().to_string()),
                        "expected [pipeline] and [zenoh] as tables and nodes as [[node]] tables".into(),
                    ))
                }
                (other, _) => {
                    return Err(err(
                        Some(line),
                        Some(other.into()),
                        "unknown top-level key (expected [pipeline], [zenoh] and [[node]])".into(),
                    ))
                }
            }
        }
        Ok(Self {
            origin: origin.into(),
            pipeline,
            zenoh,
            nodes,
        })
    }

    /// Apply one `--set node.key=value` override (`pipeline.key=value` and
    /// `zenoh.key=value` set those tables). The value is typed by the parameter it sets.
    pub fn set(&mut self, arg: &str) -> std::result::Result<(), ConfigError> {
        let err = |message: String| ConfigError {
            origin: format!("--set {arg}"),
            line: None,
            key: None,
            message,
        };
        let (path, value) = arg
            .split_once('=')
            .ok_or_else(|| err("expected node.key=value".into()))?;
        let (node, key) = path
            .split_once('.')
            .ok_or_else(|| err("expected node.key=value".into()))?;
        if key.is_empty() {
            return Err(err("the key is empty".into()));
        }
        let at = At::Set(arg.into());
        let raw = Raw::Text(value.into());
        if let Some(section) = self
            .nodes
            .iter_mut()
            .find(|s| matches!(s.entry("id").map(|e| &e.value), Some(Raw::Parsed(Value::Str(id))) if id == node))
        {
            section.set(key, at, raw);
            return Ok(());
        }
        if node == "pipeline" {
            self.pipeline.set(key, at, raw);
            return Ok(());
        }
        if node == "zenoh" {
            self.zenoh.set(key, at, raw);
            return Ok(());
        }
        let ids: Vec<String> = self.node_ids();
        Err(err(format!(
            "no node '{node}' in {} (nodes: {})",
            self.origin,
            ids.join(", ")
        )))
    }

    /// The node ids, in file order.
    pub fn node_ids(&self) -> Vec<String> {
        self.nodes
            .iter()
            .filter_map(|s| match s.entry("id").map(|e| &e.value) {
                Some(Raw::Parsed(Value::Str(id))) => Some(id.clone()),
                _ => None,
            })
            .collect()
    }

    pub(super) fn error(&self, at: &At, key: Option<String>, message: String) -> ConfigError {
        match at {
            At::Line(line) => ConfigError {
                origin: self.origin.clone(),
                line: Some(*line),
                key,
                message,
            },
            At::Set(arg) => ConfigError {
                origin: format!("--set {arg}"),
                line: None,
                key,
                message,
            },
        }
    }

    /// Type an entry against its kind.
    pub(super) fn typed(&self, entry: &Entry, kind: ParamKind, key: &str) -> std::result::Result<Value, ConfigError> {
        let value = match &entry.value {
            Raw::Parsed(v) => v.clone(),
            Raw::Text(text) if kind.is_textual() => Value::Str(text.clone()),
            Raw::Text(text) => match DeValue::parse(text) {
                Ok(v) => convert(v.get_ref()).map_err(|m| self.error(&entry.at, Some(key.into()), m))?,
                Err(_) => Value::Str(text.clone()),
            },
        };
        kind.check(value)
            .map_err(|m| self.error(&entry.at, Some(key.into()), m))
    }
}

/// Find the `[[node]]` header at or above `line` (1-based).
fn header_line(text: &str, line: usize) -> usize {
    let lines: Vec<&str> = text.lines().collect();
    (1..=line.min(lines.len()))
        .rev()
        .find(|&l| lines[l - 1].trim_start().starts_with("[["))
        .unwrap_or(line)
}
