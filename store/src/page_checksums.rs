//! A CRC32 of every page of every Parquet file dfr writes, checked as the pages are read.
//!
//! Parquet's page header has a field for a page's CRC32, but parquet-rs 60 writes none
//! (`column/page.rs`: "TODO: Add support for crc checksum") and has no writer option for it, so
//! dfr keeps its own: [`ChecksumSink`] sits under the Parquet writer and keeps the bytes of the
//! row group being written; when the row group closes, every page (header and data, as the
//! offset index locates it; a whole column chunk when a file has no offset index) gets a CRC32,
//! and the list goes in the footer's key-value metadata under [`CHECKSUMS_KEY`] as
//! `offset:length:crc` entries. [`CheckedFile`] reads such a file for the Parquet reader and
//! checks each page's CRC32 the first time any byte of it is read, so a damaged page is an
//! error naming the file (and `dfr doctor`) before its values are decoded, and a query that
//! skips pages does not pay for them. A file without the key (written by an older dfr, or by
//! another program) is read unchecked.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use bytes::Bytes;
use parquet::arrow::arrow_reader::{ArrowReaderMetadata, ArrowReaderOptions};
use parquet::errors::{ParquetError, Result};
use parquet::file::metadata::{KeyValue, ParquetMetaDataBuilder, RowGroupMetaData};
use parquet::file::reader::{ChunkReader, Length};
use sha2::{Digest, Sha256};

use crate::StoreError;

/// The footer key holding the pages' checksums.
pub const CHECKSUMS_KEY: &str = "dfr.page_crc32";

/// What a reader is told to do about a damaged file.
const DOCTOR_HINT: &str = "run `dfr doctor` to check the workspace";

/// The message for a damaged file: names it, says what is wrong and what to do.
pub(crate) fn damaged_message(path: &Path, detail: &str) -> String {
    format!("{}: the file is damaged ({detail}); {DOCTOR_HINT}", path.display())
}

/// A range of a file and the CRC32 of its bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Block {
    start: u64,
    len: u64,
    crc: u32,
}

impl Block {
    fn end(&self) -> u64 {
        self.start + self.len
    }
}

fn encode(blocks: &[Block]) -> String {
    let entries: Vec<String> =
        blocks.iter().map(|b| format!("{}:{}:{:08x}", b.start, b.len, b.crc)).collect();
    entries.join(",")
}

fn decode(text: &str) -> Option<Vec<Block>> {
    if text.is_empty() {
        return Some(Vec::new());
    }
    text.split(',')
        .map(|entry| {
            let mut parts = entry.split(':');
            let start = parts.next()?.parse().ok()?;
            let len = parts.next()?.parse().ok()?;
            let crc = u32::from_str_radix(parts.next()?, 16).ok()?;
            parts.next().is_none().then_some(Block { start, len, crc })
        })
        .collect()
}

/// The SHA-256 and size of a file, taken as it was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileDigest {
    /// SHA-256 of the file's bytes, hex.
    pub sha256: String,
    /// Its size.
    pub bytes: u64,
}

impl FileDigest {
    /// The digest of the `bytes` bytes `hasher` was given.
    pub(crate) fn of(hasher: Sha256, bytes: u64) -> Self {
        FileDigest { sha256: hex::encode(hasher.finalize()), bytes }
    }
}

/// The writer under a Parquet writer: passes bytes on, and keeps those of the row group being
/// written until its pages' checksums are taken. (A file's SHA-256 is taken below it, by
/// `file_writer_thread::Hashed`, for the files whose digest is recorded.)
pub(crate) struct ChecksumSink<W> {
    inner: W,
    position: u64,
    /// The current row group's bytes and where they start.
    kept: Option<(u64, Vec<u8>)>,
    blocks: Vec<Block>,
}

impl<W: Write> Write for ChecksumSink<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        if let Some((_, kept)) = self.kept.as_mut() {
            kept.extend_from_slice(&buf[..n]);
        }
        self.position += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Write> ChecksumSink<W> {
    /// A sink over `inner`, from its start.
    pub(crate) fn new(inner: W) -> Self {
        ChecksumSink { inner, position: 0, kept: None, blocks: Vec::new() }
    }

    /// Starts keeping bytes: a row group begins here (the writer above is flushed).
    pub(crate) fn begin_row_group(&mut self) {
        self.kept = Some((self.position, Vec::new()));
    }

    /// Takes the checksums of the closed row group `group` (the writer above is flushed), whose
    /// columns' pages have the sizes `page_sizes` (header included, data pages only, in order;
    /// `None` without an offset index), and stops keeping bytes.
    pub(crate) fn end_row_group(
        &mut self,
        group: &RowGroupMetaData,
        page_sizes: &[Option<Vec<i32>>],
    ) -> Result<()> {
        let Some((base, kept)) = self.kept.take() else {
            return Err(ParquetError::General("no row group was begun".into()));
        };
        for (c, column) in group.columns().iter().enumerate() {
            let (chunk_start, chunk_len) = column.byte_range();
            let mut ranges = Vec::new();
            let data = column.data_page_offset() as u64;
            if let Some(dictionary) = column.dictionary_page_offset() {
                ranges.push((dictionary as u64, data.saturating_sub(dictionary as u64)));
            }
            let mut at = data;
            for &size in page_sizes.get(c).and_then(Option::as_ref).into_iter().flatten() {
                ranges.push((at, size as u64));
                at += size as u64;
            }
            // The pages must tile the chunk; if they do not (or are unknown), the whole chunk
            // is one block.
            if at != chunk_start + chunk_len || ranges.iter().any(|&(_, len)| len == 0) {
                ranges = vec![(chunk_start, chunk_len)];
            }
            for (start, len) in ranges {
                let bytes = start
                    .checked_sub(base)
                    .and_then(|from| kept.get(from as usize..(from + len) as usize))
                    .ok_or_else(|| {
                        ParquetError::General(format!(
                            "column chunk {c} at byte {start} is not in the row group written"
                        ))
                    })?;
                self.blocks.push(Block { start, len, crc: crc32fast::hash(bytes) });
            }
        }
        Ok(())
    }

    /// The footer entry of every page's checksum.
    pub(crate) fn checksums(&self) -> KeyValue {
        KeyValue::new(CHECKSUMS_KEY.to_string(), encode(&self.blocks))
    }

    /// The underlying writer.
    pub(crate) fn finish(self) -> W {
        self.inner
    }
}

/// A Parquet file dfr wrote, for the Parquet reader: each page's CRC32 is checked against the
/// footer's the first time a byte of the page is read.
#[derive(Debug)]
pub struct CheckedFile {
    file: File,
    path: PathBuf,
    len: u64,
    /// Sorted by start, not overlapping.
    blocks: Vec<Block>,
    checked: Vec<AtomicBool>,
}

impl CheckedFile {
    fn damaged(&self, detail: String) -> ParquetError {
        ParquetError::General(damaged_message(&self.path, &detail))
    }

    /// Checks every block overlapping `start..start + len`; `read` holds the bytes from `start`
    /// when the caller read them already.
    fn check(&self, start: u64, len: u64, read: Option<&Bytes>) -> Result<()> {
        let end = start.saturating_add(len.max(1));
        let first = self.blocks.partition_point(|b| b.end() <= start);
        for (i, block) in self.blocks.iter().enumerate().skip(first) {
            if block.start >= end {
                break;
            }
            if self.checked[i].load(Ordering::Relaxed) {
                continue;
            }
            let inside = block.start >= start && block.end() <= start + len;
            let crc = match read {
                Some(bytes) if inside => {
                    let from = (block.start - start) as usize;
                    crc32fast::hash(&bytes[from..from + block.len as usize])
                }
                _ => crc32fast::hash(&self.file.get_bytes(block.start, block.len as usize)?),
            };
            if crc != block.crc {
                return Err(self.damaged(format!(
                    "the page at byte {} ({} bytes) has CRC32 {crc:08x}, its footer recorded {:08x}",
                    block.start, block.len, block.crc
                )));
            }
            self.checked[i].store(true, Ordering::Relaxed);
        }
        Ok(())
    }

    /// The same file opened again, for a second reader on another thread: its own file handle
    /// (a cloned handle shares the file position, and two threads seeking it would read each
    /// other's bytes), the same checksums, its own record of the pages checked. A file that is
    /// no longer the one first opened (another length) is refused as damaged.
    pub(crate) fn reopen(&self) -> std::io::Result<CheckedFile> {
        let file = File::open(&self.path)?;
        if file.metadata()?.len() != self.len {
            return Err(std::io::Error::other(damaged_message(
                &self.path,
                "it changed while it was being read",
            )));
        }
        Ok(CheckedFile {
            file,
            path: self.path.clone(),
            len: self.len,
            blocks: self.blocks.clone(),
            checked: self.blocks.iter().map(|_| AtomicBool::new(false)).collect(),
        })
    }

    /// Checks every page of the file (what `dfr doctor` does); returns how many were checked.
    pub fn check_all(&self) -> Result<usize> {
        self.check(0, self.len, None)?;
        Ok(self.blocks.len())
    }
}

impl Length for CheckedFile {
    fn len(&self) -> u64 {
        self.len
    }
}

impl ChunkReader for CheckedFile {
    type T = <File as ChunkReader>::T;

    fn get_read(&self, start: u64) -> Result<Self::T> {
        self.check(start, 1, None)?;
        self.file.get_read(start)
    }

    fn get_bytes(&self, start: u64, length: usize) -> Result<Bytes> {
        let bytes = self.file.get_bytes(start, length)?;
        self.check(start, length as u64, Some(&bytes))?;
        Ok(bytes)
    }
}

/// Opens the Parquet file `path` for reading with its pages checked: the file and its
/// metadata (read with `options`), the checksums' key removed from the metadata, so that the
/// Arrow schema read is the one written.
pub fn open_checked(
    path: &Path,
    options: ArrowReaderOptions,
) -> Result<(CheckedFile, ArrowReaderMetadata), StoreError> {
    let io = |source| StoreError::Io { path: path.to_path_buf(), source };
    let parquet_err = |source| StoreError::Parquet { path: path.to_path_buf(), source };
    let file = File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let metadata = ArrowReaderMetadata::load(&file, options.clone()).map_err(parquet_err)?;
    let parquet = metadata.metadata();
    let key_values = parquet.file_metadata().key_value_metadata();
    let recorded = key_values.and_then(|kv| kv.iter().find(|kv| kv.key == CHECKSUMS_KEY));
    let Some(recorded) = recorded else {
        let checked = CheckedFile {
            file,
            path: path.to_path_buf(),
            len,
            blocks: Vec::new(),
            checked: Vec::new(),
        };
        return Ok((checked, metadata));
    };
    let damaged =
        |detail: &str| StoreError::Damaged { path: path.to_path_buf(), detail: detail.to_string() };
    let mut blocks = decode(recorded.value.as_deref().unwrap_or_default())
        .ok_or_else(|| damaged("its footer's page checksums cannot be read"))?;
    blocks.sort_by_key(|b| b.start);
    let tiled = blocks.windows(2).all(|w| w[0].end() <= w[1].start);
    if !tiled || blocks.last().is_some_and(|b| b.end() > len) {
        return Err(damaged("its footer's page checksums name bytes outside its pages"));
    }
    let others: Vec<KeyValue> =
        key_values.into_iter().flatten().filter(|kv| kv.key != CHECKSUMS_KEY).cloned().collect();
    let stripped = ParquetMetaDataBuilder::new_from_metadata(parquet.as_ref().clone())
        .set_key_value_metadata((!others.is_empty()).then_some(others))
        .build();
    let metadata =
        ArrowReaderMetadata::try_new(Arc::new(stripped), options).map_err(parquet_err)?;
    let checked = blocks.iter().map(|_| AtomicBool::new(false)).collect();
    Ok((CheckedFile { file, path: path.to_path_buf(), len, blocks, checked }, metadata))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksums_round_trip_through_their_text() {
        let blocks = vec![
            Block { start: 4, len: 100, crc: 0xdead_beef },
            Block { start: 104, len: 7, crc: 0 },
        ];
        assert_eq!(decode(&encode(&blocks)), Some(blocks));
        assert_eq!(decode(""), Some(Vec::new()));
        assert_eq!(decode("4:100"), None);
        assert_eq!(decode("4:100:xyz"), None);
    }
}
