//! The Zenoh settings every Zenoh operator takes (session mode, endpoints,
//! scouting) and the job key of the operators that make an edge between processes.

use super::{ParamDefault, ParamKind, ParamSpec, Params};
use crate::error::Result;
use crate::io::zenoh_session::open_session;

/// The session parameters, in the order `lidarflow ops` lists them.
pub(super) const SESSION_PARAMS: [ParamSpec; 4] = [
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
        doc: "endpoints to connect to, e.g. [\"tcp/127.0.0.1:7447\"]",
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

/// An operator's own parameters followed by the session parameters, as a `&[ParamSpec]`.
macro_rules! with_session_params {
    ($($param:expr),* $(,)?) => {
        &[
            $($param,)*
            $crate::ops::zenoh_params::SESSION_PARAMS[0],
            $crate::ops::zenoh_params::SESSION_PARAMS[1],
            $crate::ops::zenoh_params::SESSION_PARAMS[2],
            $crate::ops::zenoh_params::SESSION_PARAMS[3],
        ]
    };
}
pub(super) use with_session_params;

/// The root key of a distributed job's keys.
pub(super) const JOB_PARAM: ParamSpec = ParamSpec {
    name: "job",
    kind: ParamKind::Str,
    default: ParamDefault::Value("\"lidarflow/job\""),
    doc: "root key of the job's keys (the same in every process of the job)",
};

/// A Zenoh session from the operator's session parameters.
pub(super) fn session_from(p: &Params) -> Result<zenoh::Session> {
    open_session(
        p.str("mode"),
        &p.str_list("connect"),
        &p.str_list("listen"),
        p.bool("scouting"),
    )
}
