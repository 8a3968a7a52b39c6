//! `result-sink`: the back of a worker process, publishing each processed
//! frame to the job's collector ([`crate::dist::ResultPublisher`]).

use super::zenoh_params::{session_from, with_session_params, JOB_PARAM};
use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::dist::codec::EncodeOptions;
use crate::dist::{Keys, ResultPublisher};
use crate::runtime::{NodeBody, Role};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "result-sink",
    role: Role::Sink,
    summary: "The sending end of a results edge: publishes every processed frame, whole, as a lidarflow.EdgeFrame for the job's collector.",
    params: with_session_params![
        JOB_PARAM,
        ParamSpec { name: "knn", kind: ParamKind::Bool, default: ParamDefault::Value("false"), doc: "carry the k-NN graph (else put a `geometry` node after the edge if a later stage needs it)" },
    ],
    replicable: false,
    build: |p, ctx| {
        let encode = EncodeOptions { knn: p.bool("knn") };
        Ok(NodeBody::Sink(Box::new(ResultPublisher::open(session_from(p, ctx)?, Keys::new(p.str("job")), encode)?)))
    },
};
