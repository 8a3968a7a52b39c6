//! `worker-source`: the front of a worker process, taking one frame at a time
//! from a job's work queue ([`crate::dist::WorkSource`]).

use super::zenoh_params::{session_from, with_session_params, JOB_PARAM};
use super::OpSpec;
use crate::dist::{Keys, WorkSource};
use crate::runtime::{NodeBody, Role};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "worker-source",
    role: Role::Source,
    summary: "The receiving end of a work edge: asks the job's work queue for a frame whenever the pipeline is ready for one, and holds a liveliness token so the collector notices if this worker dies.",
    params: with_session_params![JOB_PARAM],
    replicable: false,
    build: |p, ctx| Ok(NodeBody::Source(Box::new(WorkSource::open(session_from(p, ctx)?, Keys::new(p.str("job")))?))),
};
