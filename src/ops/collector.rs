//! `collector`: the source of a distributed job's output process, restoring
//! the dispatcher's order and having lost frames processed again
//! ([`crate::dist::Collector`]).

use std::time::Duration;

use super::zenoh_params::{session_from, with_session_params, JOB_PARAM};
use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::dist::{Collector, CollectorOptions, Keys};
use crate::runtime::{NodeBody, Role};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "collector",
    role: Role::Source,
    summary: "The receiving end of a results edge: the workers' results in the dispatcher's order, each once; a frame whose worker died, or that is awaited too long, is asked for again. Ends when every frame is written.",
    params: with_session_params![
        JOB_PARAM,
        ParamSpec { name: "redo_after", kind: ParamKind::Float { min: 0.1, max: f64::INFINITY }, default: ParamDefault::Value("30.0"), doc: "seconds without progress before an awaited frame is asked for again" },
    ],
    replicable: false,
    build: |p, ctx| {
        let options = CollectorOptions {
            redo_after: Duration::from_secs_f64(p.float("redo_after")),
            max_attempts: 5,
        };
        Ok(NodeBody::Source(Box::new(Collector::open(session_from(p, ctx)?, Keys::new(p.str("job")), options)?)))
    },
};
