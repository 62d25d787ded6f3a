//! A small little-endian binary codec for the store's records: explicit, versioned, and
//! independent of the engine's in-memory types (which may change without breaking the cache).

/// A record that does not decode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("corrupt {what} record: {detail}")]
pub struct Corrupt {
    /// The record type.
    pub what: &'static str,
    /// What went wrong.
    pub detail: String,
}

/// Appends values to a byte buffer.
#[derive(Default)]
pub struct Enc {
    /// The encoded bytes.
    pub buf: Vec<u8>,
}

impl Enc {
    /// Starts a record with its magic and version.
    pub fn record(magic: &[u8; 4], version: u16) -> Enc {
        let mut e = Enc::default();
        e.buf.extend_from_slice(magic);
        e.u16(version);
        e
    }
    /// Appends a byte.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// Appends a u16.
    pub fn u16(&mut self, v: u16) {
        self.buf.extend(v.to_le_bytes());
    }
    /// Appends a u32.
    pub fn u32(&mut self, v: u32) {
        self.buf.extend(v.to_le_bytes());
    }
    /// Appends a u64.
    pub fn u64(&mut self, v: u64) {
        self.buf.extend(v.to_le_bytes());
    }
    /// Appends an f32.
    pub fn f32(&mut self, v: f32) {
        self.buf.extend(v.to_le_bytes());
    }
    /// Appends an f64.
    pub fn f64(&mut self, v: f64) {
        self.buf.extend(v.to_le_bytes());
    }
    /// Appends an optional u32 (u32::MAX stands for none).
    pub fn opt_u32(&mut self, v: Option<u32>) {
        self.u32(v.unwrap_or(u32::MAX));
    }
    /// Appends a length-prefixed byte string.
    pub fn bytes(&mut self, v: &[u8]) {
        self.u32(v.len() as u32);
        self.buf.extend_from_slice(v);
    }
    /// Appends a length-prefixed UTF-8 string.
    pub fn str(&mut self, v: &str) {
        self.bytes(v.as_bytes());
    }
    /// Appends a length prefix.
    pub fn len(&mut self, n: usize) {
        self.u32(n as u32);
    }
}

/// Reads values back in the order they were written.
pub struct Dec<'a> {
    buf: &'a [u8],
    what: &'static str,
}

impl<'a> Dec<'a> {
    /// Opens a record, checking its magic; returns the decoder and the record's version.
    pub fn record(
        buf: &'a [u8],
        magic: &[u8; 4],
        what: &'static str,
    ) -> Result<(Dec<'a>, u16), Corrupt> {
        let mut d = Dec { buf, what };
        if d.take(4)? != magic {
            return Err(d.corrupt("wrong magic"));
        }
        let version = d.u16()?;
        Ok((d, version))
    }

    /// An error about this record.
    pub fn corrupt(&self, detail: impl Into<String>) -> Corrupt {
        Corrupt {
            what: self.what,
            detail: detail.into(),
        }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], Corrupt> {
        if self.buf.len() < n {
            return Err(self.corrupt("truncated"));
        }
        let (head, tail) = self.buf.split_at(n);
        self.buf = tail;
        Ok(head)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], Corrupt> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    /// Reads a byte.
    pub fn u8(&mut self) -> Result<u8, Corrupt> {
        Ok(self.take(1)?[0])
    }
    /// Reads a u16.
    pub fn u16(&mut self) -> Result<u16, Corrupt> {
        Ok(u16::from_le_bytes(self.array()?))
    }
    /// Reads a u32.
    pub fn u32(&mut self) -> Result<u32, Corrupt> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    /// Reads a u64.
    pub fn u64(&mut self) -> Result<u64, Corrupt> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    /// Reads an f32.
    pub fn f32(&mut self) -> Result<f32, Corrupt> {
        Ok(f32::from_le_bytes(self.array()?))
    }
    /// Reads an f64.
    pub fn f64(&mut self) -> Result<f64, Corrupt> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    /// Reads an optional u32.
    pub fn opt_u32(&mut self) -> Result<Option<u32>, Corrupt> {
        let v = self.u32()?;
        Ok((v != u32::MAX).then_some(v))
    }
    /// Reads a length-prefixed byte string.
    pub fn bytes(&mut self) -> Result<&'a [u8], Corrupt> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    /// Reads a length-prefixed UTF-8 string.
    pub fn str(&mut self) -> Result<String, Corrupt> {
        let b = self.bytes()?;
        String::from_utf8(b.to_vec()).map_err(|_| self.corrupt("string is not UTF-8"))
    }
    /// Reads a length prefix, refusing lengths the remaining bytes cannot hold (`min_item` bytes
    /// per item), so corrupt data cannot make us allocate gigabytes.
    pub fn len(&mut self, min_item: usize) -> Result<usize, Corrupt> {
        let n = self.u32()? as usize;
        if n.saturating_mul(min_item.max(1)) > self.buf.len() {
            return Err(self.corrupt("length exceeds record"));
        }
        Ok(n)
    }
    /// Fails unless every byte was read.
    pub fn finish(self) -> Result<(), Corrupt> {
        if self.buf.is_empty() {
            Ok(())
        } else {
            Err(self.corrupt(format!("{} trailing bytes", self.buf.len())))
        }
    }
}
