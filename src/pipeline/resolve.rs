//! Checking a parsed pipeline file against the operator registry (types,
//! ranges, required parameters, the graph) and building it.

use std::collections::BTreeMap;
use std::path::Path;

use toml::de::DeValue;

use super::file::{convert, At, PipelineFile, Section};
use super::keys::{NODE_KEYS, PIPELINE_KEYS};
use crate::error::{ConfigError, Error, Result};
use crate::ops::{
    deprecated_alias, find_op, registry, BuildContext, OpSpec, ParamDefault, ParamKind, ParamSpec, Params, Value,
    ZenohSettings, DEPRECATED, ZENOH_KEYS,
};
use crate::runtime::{check_graph, GraphNode, NodeConfig, OnError, Pipeline, Policy};

impl PipelineFile {
    /// Check everything against the registry and build the runnable pipeline.
    pub fn build(&self, ctx: &BuildContext) -> Result<Pipeline> {
        let resolved = self.resolve()?;
        let ctx = BuildContext {
            zenoh: resolved.zenoh.clone(),
            ..ctx.clone()
        };
        let mut pipeline = Pipeline::new(resolved.name.clone());
        for node in resolved.nodes {
            let body = (node.spec.build)(&node.params, &ctx)
                .map_err(|e| Error::msg(format!("{}: node '{}' ({}): {e}", self.origin, node.id, node.spec.name)))?;
            let inputs: Vec<&str> = node.inputs.iter().map(String::as_str).collect();
            *pipeline.add(&node.id, node.spec.name, &inputs, body) = node.config;
        }
        Ok(pipeline)
    }

    /// Zenoh nodes that set their own session keys beside nodes that use the
    /// `[zenoh]` table hold separate sessions: what the latter publish does not
    /// go out over the former's links (the README's live command once fell into this).
    fn warn_of_split_sessions(&self, resolved: &ResolvedPipeline) {
        let session_keys = ZENOH_KEYS.map(|k| k.name);
        let (own, table): (Vec<&ResolvedNode>, Vec<&ResolvedNode>) = resolved
            .nodes
            .iter()
            .filter(|n| n.spec.param("connect").is_some())
            .partition(|n| session_keys.iter().any(|k| n.params.has(k)));
        if !own.is_empty() && !table.is_empty() {
            let ids = |nodes: &[&ResolvedNode]| nodes.iter().map(|n| n.id.as_str()).collect::<Vec<_>>().join(", ");
            tracing::warn!(
                "{}: node(s) {} set their own Zenoh session keys while {} use the [zenoh] table, so they open separate sessions and what {} send does not go out over the links of {}; set the [zenoh] table instead (--set zenoh.connect=...)",
                self.origin,
                ids(&own),
                ids(&table),
                ids(&table),
                ids(&own)
            );
        }
    }

    /// A node of an operator that had the `edge` switch (before 0.2): the
    /// operator it now is, with a warning, and the old name whose keys are
    /// ignored rather than refused for one release.
    fn replace_edge_switch(
        &self,
        section: &Section,
        node: &str,
        op: String,
    ) -> std::result::Result<(String, Option<&'static str>), ConfigError> {
        let Some(old) = DEPRECATED.iter().find(|d| d.op == op).map(|d| d.op) else {
            return Ok((op, None));
        };
        let Some(entry) = section.entry("edge") else {
            return Ok((op, None));
        };
        let kind = ParamKind::Choice(&["none", "work", "results"]);
        let Value::Str(edge) = self.typed(entry, kind, &format!("{node}.edge"))? else {
            unreachable!("checked as a choice")
        };
        match deprecated_alias(old, &edge) {
            Some(alias) => {
                tracing::warn!(
                    "{}: node '{node}': `op = \"{old}\"` with `edge = \"{edge}\"` is deprecated: write `op = \"{}\"` (the old form goes in the next release)",
                    self.origin,
                    alias.now
                );
                Ok((alias.now.to_string(), Some(old)))
            }
            None => {
                tracing::warn!(
                    "{}: node '{node}': `edge = \"none\"` is deprecated: remove the key",
                    self.origin
                );
                Ok((op, Some(old)))
            }
        }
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
        let zenoh = self.resolve_zenoh()?;
        let resolved = ResolvedPipeline { name, zenoh, nodes };
        self.warn_of_split_sessions(&resolved);
        Ok(resolved)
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
        let (op_name, old_op) = self.replace_edge_switch(section, &prefix, op_name)?;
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
            } else if old_op.is_some_and(|old| entry.key == "edge" || meant_something_for(old, &entry.key)) {
                if entry.key != "edge" {
                    tracing::warn!(
                        "{}: `{key}` means nothing for operator '{}' and is ignored; remove it",
                        self.origin,
                        spec.name
                    );
                }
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
        self.fill_defaults(spec.params, &mut values, &here, &prefix)?;
        Ok(ResolvedNode {
            params: Params::new(id.clone(), values),
            id,
            spec,
            inputs,
            config,
        })
    }
}

impl PipelineFile {
    /// Every parameter of `specs` the node left out, at its default; a missing required one is an error.
    fn fill_defaults(
        &self,
        specs: &[ParamSpec],
        values: &mut BTreeMap<String, Value>,
        here: &At,
        prefix: &str,
    ) -> std::result::Result<(), ConfigError> {
        for param in specs {
            if values.contains_key(param.name) {
                continue;
            }
            let default = match param.default {
                ParamDefault::Value(default) => default,
                ParamDefault::Optional => continue,
                ParamDefault::Required => {
                    return Err(self.error(
                        here,
                        Some(format!("{prefix}.{}", param.name)),
                        format!(
                            "missing required parameter '{}' ({}): {}",
                            param.name,
                            param.kind.describe(),
                            param.doc
                        ),
                    ))
                }
            };
            let parsed = DeValue::parse(default).expect("registry defaults are TOML literals");
            let v = convert(parsed.get_ref()).expect("registry defaults convert");
            values.insert(
                param.name.to_string(),
                param.kind.check(v).expect("registry defaults are valid"),
            );
        }
        Ok(())
    }

    /// The `[zenoh]` table checked against [`ZENOH_KEYS`], defaults filled in.
    fn resolve_zenoh(&self) -> std::result::Result<ZenohSettings, ConfigError> {
        let mut values = BTreeMap::new();
        for entry in &self.zenoh.entries {
            let key = format!("zenoh.{}", entry.key);
            let Some(param) = ZENOH_KEYS.iter().find(|p| p.name == entry.key) else {
                let known: Vec<&str> = ZENOH_KEYS.iter().map(|p| p.name).collect();
                return Err(self.error(
                    &entry.at,
                    Some(key),
                    format!("unknown key (expected one of {})", known.join(", ")),
                ));
            };
            values.insert(entry.key.clone(), self.typed(entry, param.kind, &key)?);
        }
        self.fill_defaults(&ZENOH_KEYS, &mut values, &At::Line(self.zenoh.line), "zenoh")?;
        Ok(ZenohSettings::from_table(&Params::new("zenoh", values)))
    }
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
    /// The `[zenoh]` table (defaults where the file has none).
    pub zenoh: ZenohSettings,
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

/// Whether `key` was a parameter of the old operator `old` under some value of its `edge` switch.
fn meant_something_for(old: &str, key: &str) -> bool {
    let had = |name: &str| find_op(name).is_some_and(|spec| spec.param(key).is_some());
    had(old) || DEPRECATED.iter().filter(|d| d.op == old).any(|d| had(d.now))
}
