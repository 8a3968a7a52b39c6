//! The Zenoh session of a node (the process's, shared by every node with the
//! same settings) and the job key of the operators that make an edge between processes.

use std::sync::{Arc, Mutex};

use super::zenoh_settings::ZenohSettings;
use super::{BuildContext, ParamDefault, ParamKind, ParamSpec, Params};
use crate::error::Result;
use crate::io::zenoh_session::open_session;

/// An operator's own parameters followed by the session keys that override
/// the pipeline's `[zenoh]` table, as a `&[ParamSpec]`.
macro_rules! with_session_params {
    ($($param:expr),* $(,)?) => {
        &[
            $($param,)*
            $crate::ops::zenoh_settings::NODE_SESSION_PARAMS[0],
            $crate::ops::zenoh_settings::NODE_SESSION_PARAMS[1],
            $crate::ops::zenoh_settings::NODE_SESSION_PARAMS[2],
            $crate::ops::zenoh_settings::NODE_SESSION_PARAMS[3],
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

/// The node's Zenoh session: the pipeline's `[zenoh]` table overridden by the
/// node's own keys, shared with every node of the process that ends up with
/// the same settings.
pub(super) fn session_from(p: &Params, ctx: &BuildContext) -> Result<zenoh::Session> {
    ctx.sessions.get(&ctx.zenoh.overridden_by(p))
}

/// The Zenoh sessions of one process, one per distinct [`ZenohSettings`],
/// opened when a node first asks for them.
#[derive(Clone, Default)]
pub struct SessionCache(Arc<Mutex<Vec<(ZenohSettings, zenoh::Session)>>>);

impl SessionCache {
    fn get(&self, settings: &ZenohSettings) -> Result<zenoh::Session> {
        let mut open = self.0.lock().expect("a session opener panicked");
        if let Some((_, session)) = open.iter().find(|(s, _)| s == settings) {
            return Ok(session.clone());
        }
        let session = open_session(&settings.mode, &settings.connect, &settings.listen, settings.scouting)?;
        open.push((settings.clone(), session.clone()));
        Ok(session)
    }

    /// How many sessions this process has opened.
    pub fn len(&self) -> usize {
        self.0.lock().expect("a session opener panicked").len()
    }

    /// Whether none is open yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl std::fmt::Debug for SessionCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SessionCache({} open)", self.len())
    }
}
