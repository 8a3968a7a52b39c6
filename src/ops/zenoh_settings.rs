//! The Zenoh session settings: the pipeline's `[zenoh]` table, which every
//! Zenoh node uses unless it sets a key of its own. One process holds one
//! session per distinct setting (one, when the table alone configures it), as
//! rmw_zenoh and dora do: a publisher then reaches the peers its source came from.

use super::{ParamDefault, ParamKind, ParamSpec, Params};

/// The `[zenoh]` table's keys with their defaults, in the order `lidarflow ops` lists them.
pub const ZENOH_KEYS: [ParamSpec; 4] = [
    ParamSpec {
        name: "mode",
        kind: ParamKind::Choice(&["peer", "client"]),
        default: ParamDefault::Value("\"peer\""),
        doc: "Zenoh session mode",
    },
    ParamSpec {
        name: "connect",
        kind: ParamKind::StrList,
        default: ParamDefault::Value("[]"),
        doc: "endpoints to connect to, e.g. [\"tcp/127.0.0.1:7447\"] (a single string is a list of one)",
    },
    ParamSpec {
        name: "listen",
        kind: ParamKind::StrList,
        default: ParamDefault::Value("[]"),
        doc: "endpoints to listen on, e.g. [\"tcp/127.0.0.1:7448\"]",
    },
    ParamSpec {
        name: "scouting",
        kind: ParamKind::Bool,
        default: ParamDefault::Value("false"),
        doc: "multicast scouting (off: connect explicitly)",
    },
];

/// A Zenoh node's session keys: those of [`ZENOH_KEYS`], unset unless the
/// node overrides the pipeline's `[zenoh]` table (used by the Zenoh operators only).
#[cfg(feature = "zenoh")]
pub(super) const NODE_SESSION_PARAMS: [ParamSpec; 4] = [
    node_override(ZENOH_KEYS[0]),
    node_override(ZENOH_KEYS[1]),
    node_override(ZENOH_KEYS[2]),
    node_override(ZENOH_KEYS[3]),
];

#[cfg(feature = "zenoh")]
const fn node_override(key: ParamSpec) -> ParamSpec {
    ParamSpec {
        default: ParamDefault::Optional,
        ..key
    }
}

/// How a Zenoh session is opened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohSettings {
    /// `peer` or `client`.
    pub mode: String,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Multicast scouting.
    pub scouting: bool,
}

impl Default for ZenohSettings {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            connect: Vec::new(),
            listen: Vec::new(),
            scouting: false,
        }
    }
}

impl ZenohSettings {
    /// The settings of a checked `[zenoh]` table (defaults filled in).
    pub fn from_table(table: &Params) -> Self {
        Self::default().overridden_by(table)
    }

    /// These settings with every key `node` sets replaced by the node's value.
    pub fn overridden_by(&self, node: &Params) -> Self {
        Self {
            mode: if node.has("mode") {
                node.str("mode").to_string()
            } else {
                self.mode.clone()
            },
            connect: if node.has("connect") {
                node.str_list("connect")
            } else {
                self.connect.clone()
            },
            listen: if node.has("listen") {
                node.str_list("listen")
            } else {
                self.listen.clone()
            },
            scouting: if node.has("scouting") {
                node.bool("scouting")
            } else {
                self.scouting
            },
        }
    }
}
