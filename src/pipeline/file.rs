//! Pipeline files: strict TOML with every error located by file, line and key.
//!
//! ```toml
//! [pipeline]
//! name = "demo"
//! queue = 4              # defaults for every node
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

use std::collections::BTreeMap;
use std::path::Path;

use toml::de::{DeTable, DeValue};

use super::registry::{find_op, registry, BuildContext, OpSpec, ParamKind, Params, Value};
use crate::error::{ConfigError, Error, Result};
use crate::runtime::{check_graph, GraphNode, NodeConfig, OnError, Pipeline, Policy};

/// Keys every node accepts, whatever its operator.
pub const NODE_KEYS: &[(&str, ParamKind, &str)] = &[
    (
        "id",
        ParamKind::Str,
        "unique node name; `source` and `sink` are the pipeline's ends by convention",
    ),
    ("op", ParamKind::Str, "operator name (see `lidarflow ops`)"),
    (
        "inputs",
        ParamKind::StrList,
        "the node feeding this one (exactly one, none for sources)",
    ),
    (
        "queue",
        ParamKind::Int { min: 1, max: 4096 },
        "capacity of the input edge, frames (default 4)",
    ),
    (
        "policy",
        ParamKind::Choice(&["block", "drop-oldest"]),
        "what a full input edge does (default block)",
    ),
    (
        "replicas",
        ParamKind::Int { min: 1, max: 256 },
        "parallel instances of a stateless operator (default 1)",
    ),
    (
        "on_error",
        ParamKind::Choice(&["stop", "skip"]),
        "stop the pipeline on a failed frame, or skip it (default stop)",
    ),
];

/// Keys of the `[pipeline]` table.
pub const PIPELINE_KEYS: &[(&str, ParamKind, &str)] = &[
    ("name", ParamKind::Str, "pipeline name, shown in logs"),
    ("description", ParamKind::Str, "free text"),
    (
        "queue",
        ParamKind::Int { min: 1, max: 4096 },
        "default input queue capacity for every node",
    ),
    (
        "policy",
        ParamKind::Choice(&["block", "drop-oldest"]),
        "default edge policy for every node",
    ),
    (
        "on_error",
        ParamKind::Choice(&["stop", "skip"]),
        "default error policy for every node",
    ),
];

/// Where a setting came from.
#[derive(Debug, Clone, PartialEq)]
enum At {
    /// A line of the file.
    Line(usize),
    /// A `--set` argument.
    Set(String),
}

#[derive(Debug, Clone, PartialEq)]
enum Raw {
    /// Parsed from the file.
    Parsed(Value),
    /// Text from `--set`, typed once the operator's spec is known.
    Text(String),
}

#[derive(Debug, Clone, PartialEq)]
struct Entry {
    key: String,
    at: At,
    value: Raw,
}

#[derive(Debug, Clone, PartialEq)]
struct Section {
    line: usize,
    entries: Vec<Entry>,
}

impl Section {
    fn entry(&self, key: &str) -> Option<&Entry> {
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
    origin: String,
    pipeline: Section,
    nodes: Vec<Section>,
}

fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

fn convert(value: &DeValue<'_>) -> std::result::Result<Value, String> {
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
                ("pipeline" | "node", _) => {
                    return Err(err(
                        Some(line),
                        Some(key.get_ref().to_string()),
                        "expected [pipeline] as a table and nodes as [[node]] tables".into(),
                    ))
                }
                (other, _) => {
                    return Err(err(
                        Some(line),
                        Some(other.into()),
                        "unknown top-level key (expected [pipeline] and [[node]])".into(),
                    ))
                }
            }
        }
        Ok(Self {
            origin: origin.into(),
            pipeline,
            nodes,
        })
    }

    /// Apply one `--set node.key=value` override (`pipeline.key=value` sets the
    /// `[pipeline]` table). The value is typed by the parameter it sets.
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

    fn error(&self, at: &At, key: Option<String>, message: String) -> ConfigError {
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
    fn typed(&self, entry: &Entry, kind: ParamKind, key: &str) -> std::result::Result<Value, ConfigError> {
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

    /// Check everything against the registry and build the runnable pipeline.
    pub fn build(&self, ctx: &BuildContext) -> Result<Pipeline> {
        let resolved = self.resolve()?;
        let mut pipeline = Pipeline::new(resolved.name.clone());
        for node in resolved.nodes {
            let body = (node.spec.build)(&node.params, ctx)
                .map_err(|e| Error::msg(format!("{}: node '{}' ({}): {e}", self.origin, node.id, node.spec.name)))?;
            let inputs: Vec<&str> = node.inputs.iter().map(String::as_str).collect();
            *pipeline.add(&node.id, node.spec.name, &inputs, body) = node.config;
        }
        Ok(pipeline)
    }

    /// Check everything against the registry without building operators.
    pub fn resolve(&self) -> std::result::Result<ResolvedPipeline, ConfigError> {
        let mut defaults = NodeConfig::default();
        let mut name = Path::new(&self.origin)
            .file_stem()
            .map_or("pipeline".into(), |s| s.to_string_lossy().into_owned());
        for entry in &self.pipeline.entries {
            let key = format!("pipeline.{}", entry.key);
            let Some((_, kind, _)) = PIPELINE_KEYS.iter().find(|(k, _, _)| *k == entry.key) else {
                let known: Vec<&str> = PIPELINE_KEYS.iter().map(|k| k.0).collect();
                return Err(self.error(
                    &entry.at,
                    Some(key),
                    format!("unknown key (expected one of {})", known.join(", ")),
                ));
            };
            let v = self.typed(entry, *kind, &key)?;
            apply_common(&mut defaults, &entry.key, &v);
            if entry.key == "name" {
                if let Value::Str(s) = v {
                    name = s;
                }
            }
        }
        let mut nodes = Vec::new();
        for section in &self.nodes {
            nodes.push(self.resolve_node(section, defaults)?);
        }
        let views: Vec<GraphNode<'_>> = nodes
            .iter()
            .map(|n| GraphNode {
                id: &n.id,
                role: n.spec.role,
                inputs: &n.inputs,
            })
            .collect();
        check_graph(&views).map_err(|issue| match issue.node {
            Some(i) => {
                let section = &self.nodes[i];
                let at = section
                    .entry(issue.key)
                    .map_or(At::Line(section.line), |e| e.at.clone());
                self.error(&at, Some(format!("{}.{}", nodes[i].id, issue.key)), issue.message)
            }
            None => self.error(&At::Line(1), None, issue.message),
        })?;
        Ok(ResolvedPipeline { name, nodes })
    }

    fn resolve_node(&self, section: &Section, defaults: NodeConfig) -> std::result::Result<ResolvedNode, ConfigError> {
        let here = At::Line(section.line);
        let required = |key: &str| {
            section
                .entry(key)
                .ok_or_else(|| self.error(&here, Some(format!("node.{key}")), format!("missing key '{key}'")))
        };
        let id = match self.typed(required("id")?, ParamKind::Str, "node.id")? {
            Value::Str(s) => s,
            _ => unreachable!("checked as a string"),
        };
        let id_entry = required("id")?;
        if id.is_empty() || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
            return Err(self.error(
                &id_entry.at,
                Some("node.id".into()),
                format!("'{id}': ids use letters, digits, '-' and '_'"),
            ));
        }
        let prefix = id.clone();
        let op_entry = required("op")?;
        let op_name = match self.typed(op_entry, ParamKind::Str, &format!("{prefix}.op"))? {
            Value::Str(s) => s,
            _ => unreachable!("checked as a string"),
        };
        let spec = find_op(&op_name).ok_or_else(|| {
            let known: Vec<&str> = registry().iter().map(|s| s.name).collect();
            self.error(
                &op_entry.at,
                Some(format!("{prefix}.op")),
                format!("unknown operator '{op_name}' (known: {})", known.join(", ")),
            )
        })?;
        let mut config = defaults;
        let mut inputs = Vec::new();
        let mut values = BTreeMap::new();
        for entry in &section.entries {
            let key = format!("{prefix}.{}", entry.key);
            if let Some((_, kind, _)) = NODE_KEYS.iter().find(|(k, _, _)| *k == entry.key) {
                let v = self.typed(entry, *kind, &key)?;
                if entry.key == "inputs" {
                    if let Value::Array(items) = &v {
                        inputs = items
                            .iter()
                            .filter_map(|i| match i {
                                Value::Str(s) => Some(s.clone()),
                                _ => None,
                            })
                            .collect();
                    }
                }
                if entry.key == "replicas" && v != Value::Int(1) && !spec.replicable {
                    return Err(self.error(
                        &entry.at,
                        Some(key),
                        format!(
                            "operator '{}' keeps state across frames and cannot be replicated",
                            spec.name
                        ),
                    ));
                }
                apply_common(&mut config, &entry.key, &v);
            } else if let Some(param) = spec.param(&entry.key) {
                values.insert(entry.key.clone(), self.typed(entry, param.kind, &key)?);
            } else {
                let mut known: Vec<&str> = spec.params.iter().map(|p| p.name).collect();
                known.extend(NODE_KEYS.iter().map(|k| k.0));
                return Err(self.error(
                    &entry.at,
                    Some(key),
                    format!(
                        "unknown key for operator '{}' (its keys: {})",
                        spec.name,
                        known.join(", ")
                    ),
                ));
            }
        }
        for param in spec.params {
            if values.contains_key(param.name) {
                continue;
            }
            let Some(default) = param.default else {
                return Err(self.error(
                    &here,
                    Some(format!("{prefix}.{}", param.name)),
                    format!(
                        "missing required parameter '{}' ({}): {}",
                        param.name,
                        param.kind.describe(),
                        param.doc
                    ),
                ));
            };
            let parsed = DeValue::parse(default).expect("registry defaults are TOML literals");
            let v = convert(parsed.get_ref()).expect("registry defaults convert");
            values.insert(
                param.name.to_string(),
                param.kind.check(v).expect("registry defaults are valid"),
            );
        }
        Ok(ResolvedNode {
            params: Params::new(id.clone(), values),
            id,
            spec,
            inputs,
            config,
        })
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

fn apply_common(config: &mut NodeConfig, key: &str, value: &Value) {
    match (key, value) {
        ("queue", Value::Int(n)) => config.queue = *n as usize,
        ("replicas", Value::Int(n)) => config.replicas = *n as usize,
        ("policy", Value::Str(p)) => config.policy = Policy::from_name(p).expect("checked choice"),
        ("on_error", Value::Str(p)) => config.on_error = OnError::from_name(p).expect("checked choice"),
        _ => {}
    }
}

/// A pipeline checked against the registry.
pub struct ResolvedPipeline {
    /// Pipeline name.
    pub name: String,
    /// Nodes in file order.
    pub nodes: Vec<ResolvedNode>,
}

/// One checked node.
pub struct ResolvedNode {
    /// Node id.
    pub id: String,
    /// Its operator.
    pub spec: &'static OpSpec,
    /// Its input node ids.
    pub inputs: Vec<String>,
    /// Runtime settings.
    pub config: NodeConfig,
    /// Operator parameters, defaults filled in.
    pub params: Params,
}
