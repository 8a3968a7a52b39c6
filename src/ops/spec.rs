//! What an operator declares: its name, role, parameters (types, ranges,
//! defaults, docs) and the builder that turns checked parameters into a node.
//! The pipeline loader checks files against these; `lidarflow ops` and
//! `lidarflow schema` print them.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use super::zenoh_settings::ZenohSettings;
use crate::error::Result;
use crate::frame::ClassTable;
use crate::runtime::{NodeBody, Role};

/// A parameter value from a pipeline file or `--set`.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `true` / `false`.
    Bool(bool),
    /// An integer.
    Int(i64),
    /// A float.
    Float(f64),
    /// A string.
    Str(String),
    /// An array.
    Array(Vec<Value>),
}

impl Value {
    /// The TOML type name, for messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::Bool(_) => "boolean",
            Value::Int(_) => "integer",
            Value::Float(_) => "float",
            Value::Str(_) => "string",
            Value::Array(_) => "array",
        }
    }
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Bool(b) => write!(f, "{b}"),
            Value::Int(i) => write!(f, "{i}"),
            Value::Float(x) => write!(f, "{x:?}"),
            Value::Str(s) => write!(f, "{s:?}"),
            Value::Array(items) => {
                write!(f, "[")?;
                for (i, v) in items.iter().enumerate() {
                    if i > 0 {
                        write!(f, ", ")?;
                    }
                    write!(f, "{v}")?;
                }
                write!(f, "]")
            }
        }
    }
}

/// The type of a parameter, with its admissible range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamKind {
    /// A boolean.
    Bool,
    /// An integer in `[min, max]`.
    Int {
        /// Smallest admissible value.
        min: i64,
        /// Largest admissible value.
        max: i64,
    },
    /// A number in `[min, max]` (integers are accepted).
    Float {
        /// Smallest admissible value.
        min: f64,
        /// Largest admissible value.
        max: f64,
    },
    /// Free text.
    Str,
    /// A file path, relative to the working directory.
    Path,
    /// One of a fixed set of names.
    Choice(&'static [&'static str]),
    /// A list of strings.
    StrList,
    /// A list of exactly `len` numbers (a box's bounds, an interval).
    Floats {
        /// How many.
        len: usize,
    },
}

impl ParamKind {
    /// A short type description for docs and messages.
    pub fn describe(&self) -> String {
        match self {
            ParamKind::Bool => "bool".into(),
            ParamKind::Int { min, max } => match (*min, *max) {
                (i64::MIN, i64::MAX) => "int".into(),
                (min, i64::MAX) => format!("int >= {min}"),
                (min, max) => format!("int {min}..={max}"),
            },
            ParamKind::Float { min, max } => match (min.is_finite(), max.is_finite()) {
                (false, false) => "float".into(),
                (true, false) => format!("float >= {min}"),
                _ => format!("float {min}..={max}"),
            },
            ParamKind::Str => "string".into(),
            ParamKind::Path => "path".into(),
            ParamKind::Choice(names) => names.join(" | "),
            ParamKind::StrList => "list of strings".into(),
            ParamKind::Floats { len } => format!("list of {len} numbers"),
        }
    }

    /// Whether `--set` text for this kind is taken verbatim rather than parsed as TOML.
    pub fn is_textual(&self) -> bool {
        matches!(self, ParamKind::Str | ParamKind::Path | ParamKind::Choice(_))
    }

    /// Check (and normalise) a value against this kind.
    pub fn check(&self, value: Value) -> std::result::Result<Value, String> {
        match (self, value) {
            (ParamKind::Bool, v @ Value::Bool(_)) => Ok(v),
            (ParamKind::Int { min, max }, Value::Int(i)) => {
                if i < *min || i > *max {
                    Err(format!("{i} is out of range (expected {})", self.describe()))
                } else {
                    Ok(Value::Int(i))
                }
            }
            (ParamKind::Float { min, max }, Value::Int(i)) => {
                ParamKind::Float { min: *min, max: *max }.check(Value::Float(i as f64))
            }
            (ParamKind::Float { min, max }, Value::Float(x)) => {
                if !(x >= *min && x <= *max) {
                    Err(format!("{x} is out of range (expected {})", self.describe()))
                } else {
                    Ok(Value::Float(x))
                }
            }
            (ParamKind::Str | ParamKind::Path, v @ Value::Str(_)) => Ok(v),
            (ParamKind::Choice(names), Value::Str(s)) => {
                if names.contains(&s.as_str()) {
                    Ok(Value::Str(s))
                } else {
                    Err(format!("'{s}' is not one of {}", names.join(", ")))
                }
            }
            // `--set node.connect=tcp/...`: one value where a list is wanted is a list of one.
            (ParamKind::StrList, v @ Value::Str(_)) => Ok(Value::Array(vec![v])),
            (ParamKind::Floats { len }, Value::Array(items)) => {
                let numbers: Option<Vec<Value>> = items
                    .into_iter()
                    .map(|v| match v {
                        Value::Int(i) => Some(Value::Float(i as f64)),
                        Value::Float(x) if x.is_finite() => Some(Value::Float(x)),
                        _ => None,
                    })
                    .collect();
                match numbers {
                    Some(numbers) if numbers.len() == *len => Ok(Value::Array(numbers)),
                    _ => Err(format!("expected a list of {len} finite numbers")),
                }
            }
            (ParamKind::StrList, Value::Array(items)) => {
                if items.iter().all(|v| matches!(v, Value::Str(_))) {
                    Ok(Value::Array(items))
                } else {
                    Err("expected a list of strings".into())
                }
            }
            (_, v) => Err(format!("expected {}, got {} {v}", self.describe(), v.type_name())),
        }
    }
}

/// What a parameter is when the pipeline file leaves it out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamDefault {
    /// The file must set it.
    Required,
    /// Absent unless set: the operator falls back on something of its own (a profile's value).
    Optional,
    /// This value, as a TOML literal (`"4"`, `"\"zstd\""`).
    Value(&'static str),
}

impl ParamDefault {
    /// How `lidarflow ops` shows it.
    pub fn describe(&self) -> String {
        match self {
            ParamDefault::Required => "required".into(),
            ParamDefault::Optional => "optional".into(),
            ParamDefault::Value(v) => format!("default {v}"),
        }
    }
}

/// One parameter of an operator.
#[derive(Debug, Clone, Copy)]
pub struct ParamSpec {
    /// Key in the pipeline file.
    pub name: &'static str,
    /// Type and range.
    pub kind: ParamKind,
    /// What it is when not set.
    pub default: ParamDefault,
    /// One line of documentation.
    pub doc: &'static str,
}

/// Shared context handed to operator builders.
#[derive(Debug, Clone, Default)]
pub struct BuildContext {
    /// The class table of the pipeline.
    pub classes: Arc<ClassTable>,
    /// The pipeline's `[zenoh]` table: the session settings of every Zenoh
    /// node that does not override them.
    pub zenoh: ZenohSettings,
    /// The process's open Zenoh sessions, shared by the nodes built with this context.
    #[cfg(feature = "zenoh")]
    pub sessions: super::zenoh_params::SessionCache,
}

/// Builds a node body from checked parameters.
pub type BuildFn = fn(&Params, &BuildContext) -> Result<NodeBody>;

/// One operator: its name, role, parameters and builder.
#[derive(Clone, Copy)]
pub struct OpSpec {
    /// Name used as `op = "..."`.
    pub name: &'static str,
    /// Source, operator or sink.
    pub role: Role,
    /// One-paragraph description.
    pub summary: &'static str,
    /// Parameters beyond the common node keys.
    pub params: &'static [ParamSpec],
    /// Whether `replicas > 1` is allowed (stateless operators only).
    pub replicable: bool,
    /// The builder.
    pub build: BuildFn,
}

impl OpSpec {
    /// The spec of parameter `name`.
    pub fn param(&self, name: &str) -> Option<&ParamSpec> {
        self.params.iter().find(|p| p.name == name)
    }
}

/// Checked parameters of one node, defaults filled in.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Params {
    node: String,
    values: BTreeMap<String, Value>,
}

impl Params {
    /// Parameters for node `node`.
    pub fn new(node: impl Into<String>, values: BTreeMap<String, Value>) -> Self {
        Self {
            node: node.into(),
            values,
        }
    }

    /// The id of the node these parameters belong to.
    pub fn node(&self) -> &str {
        &self.node
    }

    fn get(&self, name: &str) -> &Value {
        self.values.get(name).unwrap_or_else(|| {
            panic!(
                "node '{}': parameter '{name}' is not declared in its spec, or is optional (read it with `optional_*`)",
                self.node
            )
        })
    }

    /// Whether parameter `name` has a value (set, or by default).
    pub fn has(&self, name: &str) -> bool {
        self.values.contains_key(name)
    }

    /// An optional float parameter, `None` when not set.
    pub fn optional_float(&self, name: &str) -> Option<f64> {
        self.has(name).then(|| self.float(name))
    }

    /// An optional integer parameter, `None` when not set.
    pub fn optional_int(&self, name: &str) -> Option<i64> {
        self.has(name).then(|| self.int(name))
    }

    /// A boolean parameter.
    pub fn bool(&self, name: &str) -> bool {
        match self.get(name) {
            Value::Bool(b) => *b,
            v => panic!("parameter '{name}' is {}, not bool", v.type_name()),
        }
    }

    /// An integer parameter.
    pub fn int(&self, name: &str) -> i64 {
        match self.get(name) {
            Value::Int(i) => *i,
            v => panic!("parameter '{name}' is {}, not int", v.type_name()),
        }
    }

    /// A float parameter.
    pub fn float(&self, name: &str) -> f64 {
        match self.get(name) {
            Value::Float(x) => *x,
            Value::Int(i) => *i as f64,
            v => panic!("parameter '{name}' is {}, not float", v.type_name()),
        }
    }

    /// A string, path or choice parameter.
    pub fn str(&self, name: &str) -> &str {
        match self.get(name) {
            Value::Str(s) => s,
            v => panic!("parameter '{name}' is {}, not string", v.type_name()),
        }
    }

    /// A path parameter.
    pub fn path(&self, name: &str) -> PathBuf {
        PathBuf::from(self.str(name))
    }

    /// A list-of-numbers parameter ([`ParamKind::Floats`]), `None` when not set.
    pub fn optional_floats(&self, name: &str) -> Option<Vec<f64>> {
        match self.values.get(name)? {
            Value::Array(items) => Some(
                items
                    .iter()
                    .map(|v| match v {
                        Value::Float(x) => *x,
                        Value::Int(i) => *i as f64,
                        v => panic!("parameter '{name}' holds {}, not numbers", v.type_name()),
                    })
                    .collect(),
            ),
            v => panic!("parameter '{name}' is {}, not a list", v.type_name()),
        }
    }

    /// A list-of-strings parameter.
    pub fn str_list(&self, name: &str) -> Vec<String> {
        match self.get(name) {
            Value::Array(items) => items
                .iter()
                .filter_map(|v| match v {
                    Value::Str(s) => Some(s.clone()),
                    _ => None,
                })
                .collect(),
            v => panic!("parameter '{name}' is {}, not a list", v.type_name()),
        }
    }
}
