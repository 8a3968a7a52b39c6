//! The messages of an MCAP file, one at a time: through the chunk index when
//! the file has a summary (only the chunks in use are held), streamed linearly
//! when it has none; or of a rosbag2 SQLite bag. Errors name the file and the
//! chunk offset or byte.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::Arc;

use mcap::sans_io::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, LinearReaderOptions, MessageReadEvent, MessageReader,
    SummaryReadEvent, SummaryReader,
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

/// The largest record, compressed or not, the readers accept (1 GiB): a point
/// cloud message is tens of MB at most, and a length read from a damaged or
/// hostile file must not become an allocation of any size it claims.
pub const RECORD_LIMIT: usize = 1 << 30;

/// Check that every chunk the index names lies inside the file, that no two
/// overlap, and that its sizes are sane: the index comes from the file, and
/// nothing is allocated by its word.
pub fn check_chunk_index(summary: &Summary, file_len: u64) -> std::result::Result<(), String> {
    let mut spans: Vec<(u64, u64)> = Vec::with_capacity(summary.chunk_indexes.len());
    for c in &summary.chunk_indexes {
        let end = c.chunk_start_offset.checked_add(c.chunk_length);
        if end.is_none_or(|e| e > file_len) {
            return Err(format!(
                "the chunk index puts a {}-byte chunk at offset {}, past the end of the {file_len}-byte file",
                c.chunk_length, c.chunk_start_offset
            ));
        }
        if c.compressed_size > c.chunk_length || c.uncompressed_size > RECORD_LIMIT as u64 {
            return Err(format!(
                "the chunk at offset {} claims {} compressed bytes in a {}-byte chunk, {} uncompressed",
                c.chunk_start_offset, c.compressed_size, c.chunk_length, c.uncompressed_size
            ));
        }
        spans.push((c.chunk_start_offset, c.chunk_length));
    }
    spans.sort_unstable();
    if let Some(w) = spans.windows(2).find(|w| w[0].0 + w[0].1 > w[1].0) {
        return Err(format!(
            "the chunk index has chunks at offsets {} and {} that overlap",
            w[0].0, w[1].0
        ));
    }
    Ok(())
}

/// The summary of a file when it has one that can be trusted: one that does
/// not parse, or whose chunk index does not fit the file, is reported and set
/// aside, and the file is read linearly instead.
pub fn usable_summary(file: &mut File, path: &Path) -> Result<Option<Summary>> {
    let file_len = file.metadata().map_err(|e| Error::file(path, e))?.len();
    match read_summary(file) {
        Ok(Some(summary)) => match check_chunk_index(&summary, file_len) {
            Ok(()) => Ok(Some(summary)),
            Err(lie) => {
                tracing::warn!("{}: {lie}; reading linearly", path.display());
                Ok(None)
            }
        },
        Ok(None) => Ok(None),
        Err(e) => {
            tracing::warn!("{}: no usable summary ({e}); reading linearly", path.display());
            Ok(None)
        }
    }
}

/// Messages of a file in log-time order (indexed) or file order (linear), within `[start, end)`.
pub(crate) enum Feed {
    Indexed {
        file: File,
        reader: Box<IndexedReader>,
        channels: HashMap<u16, Arc<Channel<'static>>>,
        buffer: Vec<u8>,
        chunk: u64,
        file_len: u64,
    },
    Linear {
        file: File,
        reader: Box<MessageReader>,
        consumed: u64,
        file_len: u64,
        start: u64,
        end: u64,
    },
    /// A rosbag2 SQLite bag ([`super::rosbag2`]), its messages as MCAP's.
    Bag(Box<super::rosbag2::BagFeed>),
}

impl Feed {
    pub(crate) fn open(path: &Path, summary: Option<&Summary>, start: u64, end: u64) -> Result<Self> {
        if super::rosbag2::is_bag(path) {
            return Ok(Feed::Bag(Box::new(super::rosbag2::BagFeed::open(path, start, end)?)));
        }
        let file = File::open(path).map_err(|e| Error::file(path, e))?;
        let file_len = file.metadata().map_err(|e| Error::file(path, e))?.len();
        match summary.filter(|s| !s.chunk_indexes.is_empty()) {
            Some(summary) => {
                let mut options = IndexedReaderOptions::new()
                    .starting_at(start)
                    .with_record_length_limit(RECORD_LIMIT);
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
                    file_len,
                })
            }
            None => Ok(Feed::Linear {
                file,
                reader: Box::new(MessageReader::new_with_options(
                    LinearReaderOptions::default().with_record_length_limit(RECORD_LIMIT),
                )),
                consumed: 0,
                file_len,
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
                file_len,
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
                if offset.checked_add(length as u64).is_none_or(|e| e > *file_len) {
                    return Err(corrupt(
                        offset,
                        &format!("a {length}-byte chunk does not fit the {file_len}-byte file"),
                    ));
                }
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
                file_len,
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
                        // A record may claim any length; never ask for more than the file still holds.
                        let left = file_len.saturating_sub(*consumed).max(1);
                        let n = n.min(usize::try_from(left).unwrap_or(usize::MAX));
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
            Feed::Bag(bag) => bag.next_message(),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    /// A real file of three one-message chunks, and its summary.
    fn three_chunks(dir: &Path) -> (std::path::PathBuf, Summary) {
        let path = dir.join("log.mcap");
        let file = std::io::BufWriter::new(File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new().chunk_size(Some(1)).create(file).unwrap();
        let channel = w.add_channel(0, "/t", "raw", &BTreeMap::new()).unwrap();
        for t in 0..3u64 {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: t as u32,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, &[7u8; 64]).unwrap();
        }
        w.finish().unwrap();
        drop(w);
        let mut summary = read_summary(&mut File::open(&path).unwrap()).unwrap().unwrap();
        // Each message in its own chunk (and the channel in the first), in file order.
        summary.chunk_indexes.sort_by_key(|c| c.chunk_start_offset);
        assert!(summary.chunk_indexes.len() >= 3);
        (path, summary)
    }

    #[test]
    fn a_chunk_index_that_lies_is_caught_before_any_allocation() {
        let dir = tempfile::tempdir().unwrap();
        let (path, summary) = three_chunks(dir.path());
        let len = std::fs::metadata(&path).unwrap().len();
        assert_eq!(check_chunk_index(&summary, len), Ok(()));
        let lie = |change: fn(&mut Summary)| {
            let mut s = summary.clone();
            change(&mut s);
            s
        };
        let huge = lie(|s| s.chunk_indexes.last_mut().unwrap().chunk_length = 1 << 40);
        let packed = lie(|s| s.chunk_indexes.last_mut().unwrap().compressed_size = 1 << 40);
        let e = check_chunk_index(&packed, len).unwrap_err();
        assert!(e.contains("1099511627776 compressed bytes"), "{e}");
        let inflated = lie(|s| s.chunk_indexes.last_mut().unwrap().uncompressed_size = 1 << 40);
        assert!(check_chunk_index(&inflated, len)
            .unwrap_err()
            .contains("1099511627776 uncompressed"));
        let e = check_chunk_index(&huge, len).unwrap_err();
        assert!(
            e.contains("1099511627776-byte chunk") && e.contains("past the end"),
            "{e}"
        );
        let past = lie(|s| s.chunk_indexes[0].chunk_start_offset = u64::MAX - 3);
        assert!(check_chunk_index(&past, len).unwrap_err().contains("past the end"));
        let overlap = lie(|s| s.chunk_indexes[1].chunk_start_offset = s.chunk_indexes[0].chunk_start_offset + 1);
        assert!(check_chunk_index(&overlap, len).unwrap_err().contains("overlap"));
        // Handed such an index anyway, the feed refuses it (at open, or at the chunk)
        // instead of allocating 1 TiB for it; the chunks before it are read.
        for summary in [&packed, &inflated] {
            let mut read = 0;
            let err = match Feed::open(&path, Some(summary), 0, u64::MAX) {
                Err(e) => e.to_string(),
                Ok(mut feed) => loop {
                    match feed.next(&path) {
                        Ok(Some(_)) => read += 1,
                        Ok(None) => panic!("the lying chunk was read"),
                        Err(e) => break e.to_string(),
                    }
                },
            };
            assert!(read <= 2);
            assert!(
                err.contains("exceeds limit") || err.contains("does not fit the"),
                "{err}"
            );
        }
    }

    #[test]
    fn a_lying_summary_is_set_aside_and_the_file_read_linearly() {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = three_chunks(dir.path());
        // The last chunk's length, patched in the file's own chunk index.
        let mut bytes = std::fs::read(&path).unwrap();
        let (_, summary) = three_chunks(dir.path());
        let ci = summary.chunk_indexes.last().unwrap();
        let mut needle = Vec::new();
        needle.extend(ci.chunk_start_offset.to_le_bytes());
        needle.extend(ci.chunk_length.to_le_bytes());
        let at = bytes
            .windows(16)
            .rposition(|w| w == needle.as_slice())
            .expect("the chunk index is in the file");
        bytes[at + 8..at + 16].copy_from_slice(&(1u64 << 40).to_le_bytes());
        std::fs::write(&path, &bytes).unwrap();
        let mut file = File::open(&path).unwrap();
        assert!(usable_summary(&mut file, &path).unwrap().is_none(), "set aside");
        let mut feed = Feed::open(&path, None, 0, u64::MAX).unwrap();
        let mut read = 0;
        while let Some(m) = feed.next(&path).unwrap() {
            assert_eq!(m.data.len(), 64);
            read += 1;
        }
        assert_eq!(read, 3, "every message, linearly");
    }
}
