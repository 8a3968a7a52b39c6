//! An MCAP file being written: channels registered once by topic and schema,
//! messages written to them, and the file finished exactly once (on drop at
//! the latest, by the mcap writer itself).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};

use super::mcap_reader::ROLE_KEY;
use crate::error::{Error, Result};

/// A schema and message encoding lidarflow writes.
#[derive(Debug, Clone, Copy)]
pub struct Schema {
    /// Schema name.
    pub name: &'static str,
    /// Schema encoding (`ros2msg`, `protobuf`, `jsonschema`).
    pub encoding: &'static str,
    /// Schema data.
    pub data: &'static [u8],
    /// Message encoding (`cdr`, `protobuf`, `json`).
    pub message_encoding: &'static str,
}

/// zstd's level for chunks. Level 1 writes point clouds 1.3-2× faster than
/// zstd's default 3, for logs 5% larger (`lidarflow bench waymo`: 2.93 MB
/// per frame against 2.78): floats barely compress, and the writer is on the
/// critical path of every converter and sink.
pub const ZSTD_LEVEL: u32 = 1;

/// zstd's worker threads: chunks compress on them while the writing thread
/// builds the next message.
pub const ZSTD_THREADS: u32 = 2;

/// An output MCAP file.
pub struct McapOut {
    path: PathBuf,
    writer: Option<Writer<BufWriter<File>>>,
    channels: HashMap<(String, &'static str), u16>,
}

impl McapOut {
    /// Create the file (and its folder); zstd chunks at [`ZSTD_LEVEL`] on [`ZSTD_THREADS`] workers.
    pub fn create(path: &Path, compression: Option<Compression>, profile: &str) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e))?;
        }
        let file = File::create(path).map_err(|e| Error::file(path, e))?;
        let writer = WriteOptions::new()
            .compression(compression)
            .compression_level(if matches!(compression, Some(Compression::Zstd)) {
                ZSTD_LEVEL
            } else {
                0
            })
            .compression_threads(ZSTD_THREADS)
            .profile(profile)
            .library(concat!("lidarflow ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| Error::msg(format!("{}: cannot start the MCAP file: {e}", path.display())))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer: Some(writer),
            channels: HashMap::new(),
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, e: mcap::McapError) -> Error {
        Error::msg(format!("{}: {e}", self.path.display()))
    }

    fn writer(&mut self) -> &mut Writer<BufWriter<File>> {
        self.writer.as_mut().expect("the file is open until finish")
    }

    /// The channel for `topic` with `schema`, marked with lidarflow `role` when given.
    pub fn channel(&mut self, topic: &str, schema: Schema, role: Option<&str>) -> Result<u16> {
        if let Some(id) = self.channels.get(&(topic.to_string(), schema.name)) {
            return Ok(*id);
        }
        let metadata: BTreeMap<String, String> = role
            .map(|r| (ROLE_KEY.to_string(), r.to_string()))
            .into_iter()
            .collect();
        let id = self.add_channel(
            topic,
            Some((schema.name, schema.encoding, schema.data)),
            schema.message_encoding,
            &metadata,
        )?;
        self.channels.insert((topic.to_string(), schema.name), id);
        Ok(id)
    }

    /// Register a channel as given (passthrough of another file's channel).
    pub fn add_channel(
        &mut self,
        topic: &str,
        schema: Option<(&str, &str, &[u8])>,
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16> {
        let w = self.writer();
        let result = match schema {
            Some((name, encoding, data)) => w.add_schema(name, encoding, data),
            None => Ok(0),
        }
        .and_then(|s| w.add_channel(s, topic, message_encoding, metadata));
        result.map_err(|e| self.err(e))
    }

    /// Write one message.
    pub fn write(
        &mut self,
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<()> {
        let header = MessageHeader {
            channel_id,
            sequence,
            log_time,
            publish_time,
        };
        let result = self.writer().write_to_known_channel(&header, data);
        result.map_err(|e| self.err(e))
    }

    /// End the current chunk and flush it to the file: what was written so far
    /// is readable even if the process is killed before [`McapOut::finish`].
    pub fn sync(&mut self) -> Result<()> {
        if let Some(w) = self.writer.as_mut() {
            let result = w.flush();
            result.map_err(|e| self.err(e))?;
        }
        Ok(())
    }

    /// Write the summary and close the file; later calls do nothing.
    pub fn finish(&mut self) -> Result<()> {
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(|e| self.err(e))?;
        }
        Ok(())
    }
}
