//! Opening a Zenoh session (TCP only) from the few settings lidarflow exposes.

use zenoh::Wait;

use crate::error::{Error, Result};

/// Bytes of shared memory a session may fill with large payloads on their way
/// out. Zenoh's default (16 MiB) holds one edge frame (8.85 MB): a second in
/// flight would fall back to the socket.
pub const SHM_POOL_BYTES: usize = 64 << 20;

/// Open a Zenoh session: `mode` peer or client, endpoints to connect to and
/// listen on, multicast scouting on or off; shared memory on.
pub fn open_session(mode: &str, connect: &[String], listen: &[String], scouting: bool) -> Result<zenoh::Session> {
    open_session_shm(mode, connect, listen, scouting, true)
}

/// [`open_session`], with Zenoh's shared memory on (a pool of
/// [`SHM_POOL_BYTES`]) or off (every payload through the socket).
pub fn open_session_shm(
    mode: &str,
    connect: &[String],
    listen: &[String],
    scouting: bool,
    shared_memory: bool,
) -> Result<zenoh::Session> {
    let mut config = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| Error::msg(format!("zenoh config {key} = {value}: {e}")))
    };
    set("mode", format!("\"{mode}\""))?;
    set(
        "connect/endpoints",
        serde_json::to_string(connect).expect("strings serialise"),
    )?;
    set(
        "listen/endpoints",
        serde_json::to_string(listen).expect("strings serialise"),
    )?;
    set("scouting/multicast/enabled", scouting.to_string())?;
    set("transport/shared_memory/enabled", shared_memory.to_string())?;
    set(
        "transport/shared_memory/transport_optimization/pool_size",
        SHM_POOL_BYTES.to_string(),
    )?;
    zenoh::open(config)
        .wait()
        .map_err(|e| Error::msg(format!("cannot open the Zenoh session: {e}")))
}
