//! ROS 2 bags in rosbag2's SQLite storage (`.db3` files and `metadata.yaml`,
//! the default recorder of ROS 2 Humble and earlier), read through `rusqlite`
//! as MCAP messages, so the reader decodes them as it decodes MCAP: the same
//! CDR, the same passthrough.
//!
//! A bag is its folder (every `.db3` in it, in split order) or one `.db3`
//! file. Each topic becomes a channel with its type as the schema name
//! (`ros2msg`, with the definition where the bag stores one, as rosbag2 does
//! from Iron on). Messages come in receive-time order, 256 at a time, so
//! memory stays bounded whatever the bag's size.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::{Channel, Message, Schema};
use rusqlite::{Connection, OpenFlags, OptionalExtension};

use crate::error::{Error, Result};

/// Messages fetched per query.
const BATCH: i64 = 256;

/// Whether `path` is a rosbag2 SQLite bag: a `.db3` file, or a folder with a
/// `metadata.yaml` and `.db3` files.
pub fn is_bag(path: &Path) -> bool {
    if path.is_dir() {
        return path.join("metadata.yaml").is_file() || !db3_files(path).unwrap_or_default().is_empty();
    }
    path.extension().is_some_and(|e| e == "db3")
}

/// The bag's `.db3` files in split order (`NAME_0.db3`, `NAME_1.db3`, ...).
fn db3_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = super::files_with_extension(dir, "db3")?;
    let split = |p: &Path| -> (u64, String) {
        let stem = p.file_stem().unwrap_or_default().to_string_lossy().into_owned();
        let index = stem.rsplit('_').next().and_then(|n| n.parse().ok()).unwrap_or(0);
        (index, stem)
    };
    files.sort_by_key(|p| split(p));
    Ok(files)
}

/// The messages of a bag in `[start, end)`, in receive-time order within each file.
pub struct BagFeed {
    files: Vec<PathBuf>,
    file: usize,
    connection: Option<Connection>,
    channels: HashMap<i64, Arc<Channel<'static>>>,
    /// Channel ids by topic, the same in every file of the bag (topic ids are per file).
    ids: HashMap<String, u16>,
    /// The last message returned: (timestamp, row id), where the next batch starts.
    after: (i64, i64),
    batch: std::collections::VecDeque<Message<'static>>,
    start: u64,
    end: u64,
}

impl BagFeed {
    /// Open the bag at `path` (a folder or a `.db3` file).
    pub fn open(path: &Path, start: u64, end: u64) -> Result<Self> {
        let files = if path.is_dir() {
            if let Ok(metadata) = std::fs::read_to_string(path.join("metadata.yaml")) {
                refuse_compressed(path, &metadata)?;
            }
            db3_files(path)?
        } else {
            vec![path.to_path_buf()]
        };
        if files.is_empty() {
            return Err(Error::Decode(format!(
                "{}: a rosbag2 folder without .db3 files",
                path.display()
            )));
        }
        let mut feed = Self {
            files,
            file: 0,
            connection: None,
            channels: HashMap::new(),
            ids: HashMap::new(),
            after: (i64::MIN, i64::MIN),
            batch: Default::default(),
            start,
            end,
        };
        feed.open_file()?;
        Ok(feed)
    }

    fn path(&self) -> &Path {
        &self.files[self.file.min(self.files.len() - 1)]
    }

    fn sql_error(&self, e: rusqlite::Error) -> Error {
        Error::Decode(format!("{}: {e}", self.path().display()))
    }

    /// Open the current file and read its topics (ids are per file in rosbag2).
    fn open_file(&mut self) -> Result<()> {
        let path = self.path().to_path_buf();
        let connection =
            Connection::open_with_flags(&path, OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(|e| self.sql_error(e))?;
        let definitions = message_definitions(&connection).map_err(|e| self.sql_error(e))?;
        let mut statement = connection
            .prepare("SELECT id, name, type, serialization_format FROM topics")
            .map_err(|e| Error::Decode(format!("{}: not a rosbag2 database: {e}", path.display())))?;
        let rows = statement
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, String>(3)?,
                ))
            })
            .and_then(|rows| rows.collect::<rusqlite::Result<Vec<_>>>())
            .map_err(|e| self.sql_error(e))?;
        drop(statement);
        self.channels.clear();
        for (id, topic, type_name, serialization) in rows {
            let next = u16::try_from(self.ids.len())
                .map_err(|_| Error::Decode(format!("{}: more than 65535 topics", path.display())))?;
            let channel_id = *self.ids.entry(topic.clone()).or_insert(next);
            let (encoding, data) = definitions
                .get(&type_name)
                .cloned()
                .unwrap_or_else(|| ("ros2msg".to_string(), Vec::new()));
            let schema = Schema {
                id: channel_id,
                name: type_name,
                encoding,
                data: Cow::Owned(data),
            };
            self.channels.insert(
                id,
                Arc::new(Channel {
                    id: channel_id,
                    topic,
                    schema: Some(Arc::new(schema)),
                    message_encoding: serialization,
                    metadata: BTreeMap::new(),
                }),
            );
        }
        self.connection = Some(connection);
        self.after = (i64::MIN, i64::MIN);
        Ok(())
    }

    /// The next batch of the current file; empty at its end.
    fn fetch(&mut self) -> Result<()> {
        let connection = self.connection.as_ref().expect("a file is open");
        let start = i64::try_from(self.start).unwrap_or(i64::MAX);
        let end = i64::try_from(self.end).unwrap_or(i64::MAX);
        let (t, id) = self.after;
        let mut statement = connection
            .prepare_cached(
                "SELECT id, topic_id, timestamp, data FROM messages \
                 WHERE timestamp >= ?1 AND timestamp < ?2 AND (timestamp > ?3 OR (timestamp = ?3 AND id > ?4)) \
                 ORDER BY timestamp, id LIMIT ?5",
            )
            .map_err(|e| Error::Decode(format!("{}: {e}", self.files[self.file].display())))?;
        let rows = statement
            .query_map(rusqlite::params![start, end, t, id, BATCH], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, Vec<u8>>(3)?,
                ))
            })
            .and_then(|rows| rows.collect::<rusqlite::Result<Vec<_>>>())
            .map_err(|e| Error::Decode(format!("{}: {e}", self.files[self.file].display())))?;
        drop(statement);
        for (row, topic_id, timestamp, data) in rows {
            self.after = (timestamp, row);
            let channel = self.channels.get(&topic_id).cloned().ok_or_else(|| {
                Error::Decode(format!(
                    "{}: message {row} is on topic id {topic_id}, which the topics table does not list",
                    self.path().display()
                ))
            })?;
            let time = u64::try_from(timestamp).map_err(|_| {
                Error::Decode(format!(
                    "{}: message {row} has a negative timestamp {timestamp}",
                    self.path().display()
                ))
            })?;
            self.batch.push_back(Message {
                channel,
                sequence: 0,
                log_time: time,
                publish_time: time,
                data: Cow::Owned(data),
            });
        }
        Ok(())
    }

    /// The next message, `None` after the last file's last.
    pub fn next_message(&mut self) -> Result<Option<Message<'static>>> {
        loop {
            if let Some(m) = self.batch.pop_front() {
                return Ok(Some(m));
            }
            self.fetch()?;
            if !self.batch.is_empty() {
                continue;
            }
            if self.file + 1 >= self.files.len() {
                return Ok(None);
            }
            self.file += 1;
            self.open_file()?;
        }
    }
}

/// Message definitions by type, where the bag keeps them (rosbag2 from Iron on).
fn message_definitions(connection: &Connection) -> rusqlite::Result<HashMap<String, (String, Vec<u8>)>> {
    let has_table: Option<String> = connection
        .query_row(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name = 'message_definitions'",
            [],
            |r| r.get(0),
        )
        .optional()?;
    if has_table.is_none() {
        return Ok(HashMap::new());
    }
    let mut statement =
        connection.prepare("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")?;
    let rows = statement.query_map([], |r| {
        Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?, r.get::<_, String>(2)?))
    })?;
    let mut out = HashMap::new();
    for row in rows {
        let (type_name, encoding, definition) = row?;
        if !definition.is_empty() {
            out.insert(type_name, (encoding, definition.into_bytes()));
        }
    }
    Ok(out)
}

/// A bag whose files or messages rosbag2 compressed cannot be read as SQLite.
fn refuse_compressed(path: &Path, metadata: &str) -> Result<()> {
    let format = metadata
        .lines()
        .find_map(|l| l.trim().strip_prefix("compression_format:"))
        .map(|v| v.trim().trim_matches(|c| c == '\'' || c == '"'))
        .unwrap_or("");
    if !format.is_empty() {
        return Err(Error::Decode(format!(
            "{}: a {format}-compressed bag; decompress it first (`ros2 bag decompress`)",
            path.display()
        )));
    }
    Ok(())
}
