//! TFRecord files: each record is a little-endian u64 length, the masked
//! CRC-32C of those 8 bytes, the data, and the masked CRC-32C of the data.
//! Both checksums are verified; a record is read only once its length is
//! known to fit in what the file still holds, so memory stays bounded by the
//! largest record, whatever a damaged file claims.

use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// TensorFlow's CRC mask: rotate right by 15 and add a constant, so a CRC of
/// data that holds CRCs is not itself trivially structured.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// The records of one TFRecord file, in order.
pub struct TfRecordReader<R> {
    input: R,
    path: PathBuf,
    /// Bytes the file still holds (the bound on any length it claims).
    left: u64,
    index: u64,
}

impl TfRecordReader<std::io::BufReader<std::fs::File>> {
    /// Open `path`.
    pub fn open(path: &Path) -> Result<Self> {
        let file = std::fs::File::open(path).map_err(|e| Error::file(path, e))?;
        let left = file.metadata().map_err(|e| Error::file(path, e))?.len();
        Ok(Self::new(std::io::BufReader::new(file), path, left))
    }
}

impl<R: Read> TfRecordReader<R> {
    /// Records from `input` of `len` bytes; `path` names it in errors.
    pub fn new(input: R, path: &Path, len: u64) -> Self {
        Self {
            input,
            path: path.to_path_buf(),
            left: len,
            index: 0,
        }
    }

    fn error(&self, what: &str) -> Error {
        Error::Decode(format!("{}: record {}: {what}", self.path.display(), self.index))
    }

    fn read_exact(&mut self, buf: &mut [u8], what: &str) -> Result<()> {
        self.input
            .read_exact(buf)
            .map_err(|e| self.error(&format!("truncated in its {what} ({e})")))?;
        self.left -= buf.len() as u64;
        Ok(())
    }

    /// The next record's data, `None` at the end of the file.
    pub fn next_record(&mut self) -> Result<Option<Vec<u8>>> {
        if self.left == 0 {
            return Ok(None);
        }
        if self.left < 16 {
            return Err(self.error(&format!(
                "truncated: {} bytes left, a record needs 16 or more",
                self.left
            )));
        }
        let mut header = [0u8; 12];
        self.read_exact(&mut header, "header")?;
        let len_bytes: [u8; 8] = header[..8].try_into().expect("8 bytes");
        let crc = u32::from_le_bytes(header[8..].try_into().expect("4 bytes"));
        if masked_crc32c(&len_bytes) != crc {
            return Err(self.error("the CRC of its length does not match"));
        }
        let len = u64::from_le_bytes(len_bytes);
        if len.saturating_add(4) > self.left {
            return Err(self.error(&format!(
                "truncated: it claims {len} bytes but the file holds {} more",
                self.left.saturating_sub(4)
            )));
        }
        let mut data = vec![0u8; len as usize];
        self.read_exact(&mut data, "data")?;
        let mut footer = [0u8; 4];
        self.read_exact(&mut footer, "data CRC")?;
        if masked_crc32c(&data) != u32::from_le_bytes(footer) {
            return Err(self.error("the CRC of its data does not match"));
        }
        self.index += 1;
        Ok(Some(data))
    }

    /// The index the next record will have (records read so far).
    pub fn index(&self) -> u64 {
        self.index
    }
}

/// Append one record of `data` to `out` (test data, tools).
pub fn write_record(out: &mut Vec<u8>, data: &[u8]) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_all(bytes: &[u8]) -> Result<Vec<Vec<u8>>> {
        let mut r = TfRecordReader::new(bytes, Path::new("t.tfrecord"), bytes.len() as u64);
        let mut out = Vec::new();
        while let Some(d) = r.next_record()? {
            out.push(d);
        }
        Ok(out)
    }

    #[test]
    fn the_crc_is_crc32c_masked_as_tensorflow_does() {
        // CRC-32C("123456789") is 0xe3069283 (the standard check value).
        let crc = crc32c::crc32c(b"123456789");
        assert_eq!(crc, 0xe306_9283);
        assert_eq!(
            masked_crc32c(b"123456789"),
            crc.rotate_right(15).wrapping_add(0xa282_ead8)
        );
    }

    #[test]
    fn records_round_trip_and_damage_names_the_record() {
        let mut bytes = Vec::new();
        write_record(&mut bytes, b"first");
        write_record(&mut bytes, b"");
        write_record(&mut bytes, &[7u8; 300]);
        assert_eq!(
            read_all(&bytes).unwrap(),
            [b"first".to_vec(), Vec::new(), vec![7u8; 300]]
        );
        let err = |bytes: &[u8]| read_all(bytes).unwrap_err().to_string();
        let mut bad = bytes.clone();
        bad[0] ^= 1; // the first length
        assert!(err(&bad).contains("record 0: the CRC of its length"), "{}", err(&bad));
        let mut bad = bytes.clone();
        bad[12 + 2] ^= 1; // the first record's data
        assert!(err(&bad).contains("record 0: the CRC of its data"));
        let second = 12 + 5 + 4;
        let e = err(&bytes[..bytes.len() - 10]);
        assert!(e.contains("record 2") && e.contains("file holds"), "{e}");
        assert!(err(&bytes[..second + 7]).contains("record 1: truncated"));
        // A length that claims more than the file: refused before any allocation.
        let mut huge = Vec::new();
        let len = (1u64 << 50).to_le_bytes();
        huge.extend_from_slice(&len);
        huge.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
        huge.extend_from_slice(&[0u8; 8]);
        assert!(err(&huge).contains("claims 1125899906842624 bytes"));
    }
}
