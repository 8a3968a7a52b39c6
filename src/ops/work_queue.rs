//! `work-queue`: the dispatcher at the end of a distributed job's source
//! process, serving frames to workers ([`crate::dist::WorkQueue`]).

use std::time::Duration;

use super::zenoh_params::{session_from, with_session_params, JOB_PARAM};
use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::dist::codec::EncodeOptions;
use crate::dist::{Keys, WorkQueue, WorkQueueOptions};
use crate::runtime::{NodeBody, Role};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "work-queue",
    role: Role::Sink,
    summary: "The sending end of an edge between processes: numbers frames with gapless tickets and hands each to the next free worker through a queryable work queue, keeping it until the collector reports it written.",
    params: with_session_params![
        JOB_PARAM,
        ParamSpec { name: "window", kind: ParamKind::Int { min: 1, max: 4096 }, default: ParamDefault::Value("16"), doc: "frames held until the collector confirms them (the source waits beyond)" },
        ParamSpec { name: "drain_timeout", kind: ParamKind::Float { min: 0.0, max: f64::INFINITY }, default: ParamDefault::Value("600.0"), doc: "seconds the end of the run waits for the collector to confirm every frame" },
        ParamSpec { name: "knn", kind: ParamKind::Bool, default: ParamDefault::Value("false"), doc: "carry the k-NN graph (else put a `geometry` node after the edge if a later stage needs it)" },
    ],
    replicable: false,
    build: |p, ctx| {
        let options = WorkQueueOptions {
            window: p.int("window") as usize,
            drain_timeout: Duration::from_secs_f64(p.float("drain_timeout")),
            encode: EncodeOptions { knn: p.bool("knn") },
        };
        Ok(NodeBody::Sink(Box::new(WorkQueue::open(session_from(p, ctx)?, Keys::new(p.str("job")), options)?)))
    },
};
