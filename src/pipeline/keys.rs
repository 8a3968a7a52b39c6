//! The keys every pipeline file accepts whatever its operators: the
//! `[pipeline]` table's and every node's.

use crate::ops::ParamKind;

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
