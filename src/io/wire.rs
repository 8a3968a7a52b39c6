//! Readers and a writer for the two ROS serialisations: CDR (ROS 2, with
//! alignment and an encapsulation header) and the ROS 1 wire format (packed,
//! little-endian). Our own small code rather than a serde-based CDR crate: the
//! point buffer is borrowed from the message, never copied, and every length
//! is checked against the bytes left before anything is allocated.

use crate::error::{Error, Result};

/// Sequential reads of ROS message primitives.
pub trait WireRead<'a> {
    /// One byte.
    fn u8(&mut self) -> Result<u8>;
    /// A 32-bit unsigned integer.
    fn u32(&mut self) -> Result<u32>;
    /// A 32-bit signed integer.
    fn i32(&mut self) -> Result<i32> {
        Ok(self.u32()? as i32)
    }
    /// A 64-bit float.
    fn f64(&mut self) -> Result<f64>;
    /// A string (borrowed).
    fn string(&mut self) -> Result<&'a str>;
    /// `n` raw bytes (borrowed).
    fn bytes(&mut self, n: usize) -> Result<&'a [u8]>;
    /// Bytes not yet read.
    fn remaining(&self) -> usize;
    /// A sequence length, checked so that `len * min_element_bytes` fits in what is left.
    fn seq_len(&mut self, min_element_bytes: usize) -> Result<usize> {
        let n = self.u32()? as usize;
        if n.saturating_mul(min_element_bytes.max(1)) > self.remaining() {
            return Err(Error::Decode(format!(
                "sequence of {n} elements does not fit in the {} bytes left",
                self.remaining()
            )));
        }
        Ok(n)
    }
}

/// `n` bytes of `data` at `*pos`, advancing it; the error says what was being read.
fn advance<'a>(data: &'a [u8], pos: &mut usize, n: usize, what: &str) -> Result<&'a [u8]> {
    let end = pos.checked_add(n).filter(|&e| e <= data.len());
    let end = end.ok_or_else(|| short(what, n, *pos, data.len()))?;
    let out = &data[*pos..end];
    *pos = end;
    Ok(out)
}

fn short(what: &str, need: usize, pos: usize, len: usize) -> Error {
    Error::Decode(format!(
        "message ends early: {what} needs {need} bytes at offset {pos}, message is {len} bytes"
    ))
}

/// A CDR (XCDR1, plain) reader; alignment is relative to the end of the 4-byte encapsulation header.
pub struct CdrReader<'a> {
    data: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Read the encapsulation header and position at the body.
    pub fn new(data: &'a [u8]) -> Result<Self> {
        if data.len() < 4 {
            return Err(short("the CDR encapsulation header", 4, 0, data.len()));
        }
        let big_endian = match (data[0], data[1]) {
            (0, 0) => true,
            (0, 1) => false,
            (a, b) => {
                return Err(Error::Decode(format!(
                    "unsupported CDR encapsulation 0x{a:02x}{b:02x} (expected plain CDR, 0x0000 or 0x0001)"
                )))
            }
        };
        Ok(Self {
            data,
            pos: 4,
            big_endian,
        })
    }

    fn align(&mut self, n: usize) {
        let rel = self.pos - 4;
        self.pos += (n - rel % n) % n;
    }

    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        self.align(N);
        Ok(advance(self.data, &mut self.pos, N, what)?
            .try_into()
            .expect("slice of N bytes"))
    }
}

impl<'a> WireRead<'a> for CdrReader<'a> {
    fn u8(&mut self) -> Result<u8> {
        Ok(self.take::<1>("a byte")?[0])
    }
    fn u32(&mut self) -> Result<u32> {
        let b = self.take::<4>("a uint32")?;
        Ok(if self.big_endian {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }
    fn f64(&mut self) -> Result<f64> {
        let b = self.take::<8>("a float64")?;
        Ok(if self.big_endian {
            f64::from_be_bytes(b)
        } else {
            f64::from_le_bytes(b)
        })
    }
    fn string(&mut self) -> Result<&'a str> {
        // CDR strings count their NUL terminator.
        let n = self.seq_len(1)?;
        let raw = self.bytes(n)?;
        let text = raw.strip_suffix(&[0]).unwrap_or(raw);
        std::str::from_utf8(text).map_err(|_| Error::Decode("string is not UTF-8".into()))
    }
    fn bytes(&mut self, n: usize) -> Result<&'a [u8]> {
        advance(self.data, &mut self.pos, n, "a byte array")
    }
    fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }
}

/// A ROS 1 reader: little-endian, no alignment, strings without terminator.
pub struct Ros1Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Ros1Reader<'a> {
    /// Read from the start of a message.
    pub fn new(data: &'a [u8]) -> Self {
        Self { data, pos: 0 }
    }

    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        Ok(advance(self.data, &mut self.pos, N, what)?
            .try_into()
            .expect("slice of N bytes"))
    }
}

impl<'a> WireRead<'a> for Ros1Reader<'a> {
    fn u8(&mut self) -> Result<u8> {
        Ok(self.take::<1>("a byte")?[0])
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take::<4>("a uint32")?))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take::<8>("a float64")?))
    }
    fn string(&mut self) -> Result<&'a str> {
        let n = self.seq_len(1)?;
        std::str::from_utf8(self.bytes(n)?).map_err(|_| Error::Decode("string is not UTF-8".into()))
    }
    fn bytes(&mut self, n: usize) -> Result<&'a [u8]> {
        advance(self.data, &mut self.pos, n, "a byte array")
    }
    fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }
}

/// A little-endian writer of either serialisation: CDR (encapsulation 0x0001,
/// aligned, NUL-terminated strings) or ROS 1 (packed, bare strings).
pub struct WireWriter {
    buf: Vec<u8>,
    ros1: bool,
}

impl Default for WireWriter {
    fn default() -> Self {
        Self::cdr(256)
    }
}

impl WireWriter {
    /// A CDR writer with room for `n` bytes, the encapsulation header written.
    pub fn cdr(n: usize) -> Self {
        let mut buf = Vec::with_capacity(n + 4);
        buf.extend_from_slice(&[0, 1, 0, 0]);
        Self { buf, ros1: false }
    }

    /// A ROS 1 writer with room for `n` bytes.
    pub fn ros1(n: usize) -> Self {
        Self {
            buf: Vec::with_capacity(n),
            ros1: true,
        }
    }

    /// Whether this writes ROS 1.
    pub fn is_ros1(&self) -> bool {
        self.ros1
    }

    fn align(&mut self, n: usize) {
        if self.ros1 {
            return;
        }
        let rel = self.buf.len() - 4;
        let pad = (n - rel % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// One byte.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// A boolean.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }
    /// A 32-bit unsigned integer.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A 32-bit signed integer.
    pub fn i32(&mut self, v: i32) {
        self.u32(v as u32);
    }
    /// A 64-bit float.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A string (CDR: with its NUL terminator).
    pub fn string(&mut self, s: &str) {
        if self.ros1 {
            self.u32(s.len() as u32);
            self.buf.extend_from_slice(s.as_bytes());
        } else {
            self.u32(s.len() as u32 + 1);
            self.buf.extend_from_slice(s.as_bytes());
            self.buf.push(0);
        }
    }
    /// A `uint8[]` sequence: length then bytes; returns the writable byte range.
    pub fn byte_seq(&mut self, n: usize) -> &mut [u8] {
        self.u32(n as u32);
        let start = self.buf.len();
        self.buf.resize(start + n, 0);
        &mut self.buf[start..]
    }
    /// The message bytes.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// A message laid out around its bulk (a cloud's packed points): the bytes
/// before it, its length and the bytes after it, so that the whole message can
/// be written once, straight into the buffer that carries it (a `Vec`, or a
/// shared-memory buffer of Zenoh's), without encoding the points elsewhere first.
#[derive(Debug, Clone, PartialEq)]
pub struct FramedMessage {
    /// Everything before the bulk, its length prefix included.
    pub head: Vec<u8>,
    /// Bytes of the bulk.
    pub body: usize,
    /// Everything after it.
    pub tail: Vec<u8>,
}

impl FramedMessage {
    /// Bytes of the whole message.
    pub fn len(&self) -> usize {
        self.head.len() + self.body + self.tail.len()
    }

    /// Whether the message has no bytes at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Write the message into `out` (exactly [`len`](Self::len) bytes), `fill` writing the bulk in place.
    pub fn write(&self, out: &mut [u8], fill: impl FnOnce(&mut [u8])) {
        assert_eq!(out.len(), self.len(), "a framed message fills its buffer exactly");
        let (head, rest) = out.split_at_mut(self.head.len());
        let (body, tail) = rest.split_at_mut(self.body);
        head.copy_from_slice(&self.head);
        fill(body);
        tail.copy_from_slice(&self.tail);
    }

    /// The message as a new `Vec`.
    pub fn to_vec(&self, fill: impl FnOnce(&mut [u8])) -> Vec<u8> {
        let mut out = vec![0u8; self.len()];
        self.write(&mut out, fill);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_aligns_relative_to_the_body() {
        let mut w = WireWriter::default();
        w.u8(7);
        w.u32(0x0102_0304);
        w.string("ab");
        w.f64(1.5);
        let bytes = w.finish();
        // header(4) u8(1) pad(3) u32(4) len(4) "ab\0"(3) pad(1) f64(8): the f64 sits at body offset 16
        assert_eq!(bytes.len(), 4 + 1 + 3 + 4 + 4 + 3 + 1 + 8);
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.u32().unwrap(), 0x0102_0304);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn ros1_is_packed_with_bare_strings() {
        let mut w = WireWriter::ros1(16);
        w.u8(1);
        w.string("ab");
        w.u32(9);
        let bytes = w.finish();
        assert_eq!(bytes, [1, 2, 0, 0, 0, b'a', b'b', 9, 0, 0, 0]);
        let mut r = Ros1Reader::new(&bytes);
        assert_eq!((r.u8().unwrap(), r.string().unwrap(), r.u32().unwrap()), (1, "ab", 9));
    }

    #[test]
    fn lengths_are_checked_before_use() {
        let mut bytes = vec![0, 1, 0, 0];
        bytes.extend_from_slice(&u32::MAX.to_le_bytes());
        let mut r = CdrReader::new(&bytes).unwrap();
        assert!(r.seq_len(1).is_err());
        let mut r1 = Ros1Reader::new(&[255, 255, 255, 255, 1]);
        assert!(r1.string().is_err());
        assert!(CdrReader::new(&[0x00, 0x02, 0, 0]).is_err());
    }
}
