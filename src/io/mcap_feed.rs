//! The messages of an MCAP file, one at a time: through the chunk index when
//! the file has a summary (only the chunks in use are held), streamed linearly
//! when it has none. Errors name the file and the chunk offset or byte.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::Arc;

use mcap::sans_io::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, MessageReadEvent, MessageReader, SummaryReadEvent,
    SummaryReader,
};
use mcap::{Channel, Message, Summary};

use crate::error::{Error, Result};

/// Read the summary of a file with a seekable reader; `None` when it has none.
pub fn read_summary(file: &mut File) -> Result<Option<Summary>> {
    let mut reader = SummaryReader::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| Error::Decode(e.to_string()))? {
            SummaryReadEvent::ReadRequest(n) => {
                let k = file.read(reader.insert(n)).map_err(|e| Error::Decode(e.to_string()))?;
                reader.notify_read(k);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(|e| Error::Decode(e.to_string()))?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Messages of a file in log-time order (indexed) or file order (linear), within `[start, end)`.
pub(crate) enum Feed {
    Indexed {
        file: File,
        reader: Box<IndexedReader>,
        channels: HashMap<u16, Arc<Channel<'static>>>,
        buffer: Vec<u8>,
        chunk: u64,
    },
    Linear {
        file: File,
        reader: Box<MessageReader>,
        consumed: u64,
        start: u64,
        end: u64,
    },
}

impl Feed {
    pub(crate) fn open(path: &Path, summary: Option<&Summary>, start: u64, end: u64) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::file(path, e))?;
        match summary.filter(|s| !s.chunk_indexes.is_empty()) {
            Some(summary) => {
                let mut options = IndexedReaderOptions::new().starting_at(start);
                if end != u64::MAX {
                    options = options.ending_before(end);
                }
                let reader = IndexedReader::new_with_options(summary, options)
                    .map_err(|e| Error::Decode(format!("{}: bad chunk index: {e}", path.display())))?;
                Ok(Feed::Indexed {
                    file,
                    reader: Box::new(reader),
                    channels: summary.channels.clone(),
                    buffer: Vec::new(),
                    chunk: 0,
                })
            }
            None => Ok(Feed::Linear {
                file,
                reader: Box::new(MessageReader::new()),
                consumed: 0,
                start,
                end,
            }),
        }
    }

    pub(crate) fn next(&mut self, path: &Path) -> Result<Option<Message<'static>>> {
        match self {
            Feed::Indexed {
                file,
                reader,
                channels,
                buffer,
                chunk,
            } => loop {
                let corrupt = |at: u64, e: &dyn std::fmt::Display| {
                    Error::Decode(format!(
                        "{}: corrupt or truncated chunk at offset {at}: {e}",
                        path.display()
                    ))
                };
                let event = match reader.next_event() {
                    None => return Ok(None),
                    Some(event) => event.map_err(|e| corrupt(*chunk, &e))?,
                };
                let (offset, length) = match event {
                    IndexedReadEvent::ReadChunkRequest { offset, length } => (offset, length),
                    IndexedReadEvent::Message { header, data } => {
                        let channel = channels.get(&header.channel_id).cloned().ok_or_else(|| {
                            corrupt(*chunk, &format!("message on unknown channel {}", header.channel_id))
                        })?;
                        return Ok(Some(Message {
                            channel,
                            sequence: header.sequence,
                            log_time: header.log_time,
                            publish_time: header.publish_time,
                            data: Cow::Owned(data.to_vec()),
                        }));
                    }
                };
                *chunk = offset;
                buffer.resize(length, 0);
                file.seek(SeekFrom::Start(offset))
                    .and_then(|_| file.read_exact(buffer))
                    .map_err(|e| corrupt(offset, &format!("cannot read {length} bytes: {e}")))?;
                reader
                    .insert_chunk_record_data(offset, buffer)
                    .map_err(|e| corrupt(offset, &e))?;
            },
            Feed::Linear {
                file,
                reader,
                consumed,
                start,
                end,
            } => loop {
                match reader.next_event() {
                    None => return Ok(None),
                    Some(Err(e)) => {
                        return Err(Error::Decode(format!(
                            "{}: corrupt or truncated after byte {consumed}: {e}",
                            path.display()
                        )))
                    }
                    Some(Ok(MessageReadEvent::ReadRequest(n))) => {
                        let k = file.read(reader.insert(n)).map_err(|e| Error::file(path, e))?;
                        reader.notify_read(k);
                        *consumed += k as u64;
                    }
                    Some(Ok(MessageReadEvent::Message(m))) => {
                        if m.log_time >= *start && m.log_time < *end {
                            return Ok(Some(m));
                        }
                    }
                }
            },
        }
    }
}
