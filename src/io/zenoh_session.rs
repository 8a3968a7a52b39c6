//! Opening a Zenoh session (TCP only) from the few settings lidarflow exposes.

use zenoh::Wait;

use crate::error::{Error, Result};

/// Open a Zenoh session: `mode` peer or client, endpoints to connect to and
/// listen on, multicast scouting on or off.
pub fn open_session(mode: &str, connect: &[String], listen: &[String], scouting: bool) -> Result<zenoh::Session> {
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
    zenoh::open(config)
        .wait()
        .map_err(|e| Error::msg(format!("cannot open the Zenoh session: {e}")))
}
