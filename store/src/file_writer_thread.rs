//! A file written by a thread of its own: the writer's caller fills buffers, and the `write`
//! system calls (the kernel's copy of every byte into the page cache) run beside it.
//!
//! The summaries' encoder was the critical path of `dfr mine`, and a tenth of all its samples
//! were the kernel copying `summaries.parquet` (about 190 MB on the 100 000-object panel) into
//! the page cache, inside its `write` calls: on two cores, that copy can run beside the
//! encoding of the next row group instead of before it. And the file's writeback to the disk
//! is started as its chunks are written ([`Writeback`]), so that the `fsync` before the file
//! is renamed into place has little left to wait for (it took 0.12 s of the end of a
//! 100 000-object `dfr mine`, with every other thread done).

use std::io::{self, Write};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use sha2::{Digest, Sha256};

use crate::FileDigest;

/// What the thread writes to: a [`Write`] that may start writing its bytes back to the disk
/// early. Only the start is asked for, never a wait: the caller's `fsync` still makes the
/// file durable.
pub trait Writeback: Write + Send + 'static {
    /// Starts writing back bytes `from..from + len`, already written; by default nothing.
    fn start_writeback(&self, _from: u64, _len: u64) {}
}

impl Writeback for Vec<u8> {}

impl Writeback for std::fs::File {
    #[cfg(target_os = "linux")]
    fn start_writeback(&self, from: u64, len: u64) {
        use std::os::fd::AsRawFd;
        let (Ok(from), Ok(len)) = (i64::try_from(from), i64::try_from(len)) else { return };
        // SAFETY: a plain system call on a file descriptor this `File` owns and keeps open for
        // the call's length; it reads no memory of ours. A failure only means the final fsync
        // does all the work, as it would without this call.
        unsafe {
            libc::sync_file_range(self.as_raw_fd(), from, len, libc::SYNC_FILE_RANGE_WRITE);
        }
    }
}

/// A [`Writeback`] that takes the SHA-256 of every byte it passes on. Under a
/// [`FileWriterThread`], a file's digest is then taken on the thread that writes it, beside the
/// encoding, rather than by the encoder between its row groups (the digest of a 190 MB
/// `summaries.parquet` is about a tenth of a second of one core).
#[derive(Debug)]
pub struct Hashed<W> {
    inner: W,
    hasher: Sha256,
    bytes: u64,
}

impl<W: Writeback> Hashed<W> {
    /// Hashes what is written to `inner` from now on.
    pub fn new(inner: W) -> Self {
        Hashed { inner, hasher: Sha256::new(), bytes: 0 }
    }

    /// `inner` and the digest of every byte written to it through this.
    pub fn finish(self) -> (W, FileDigest) {
        (self.inner, FileDigest::of(self.hasher, self.bytes))
    }
}

impl<W: Writeback> Write for Hashed<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Writeback> Writeback for Hashed<W> {
    fn start_writeback(&self, from: u64, len: u64) {
        self.inner.start_writeback(from, len);
    }
}

/// Bytes gathered before they are handed to the thread.
const CHUNK: usize = 1 << 20;
/// Chunks in flight: the most the writer holds, whatever the file's size.
const CHUNKS: usize = 4;

/// A [`Write`] whose bytes a named thread writes to `W`, in order, a chunk at a time. Call
/// [`finish`](Self::finish) to wait for every byte and learn of any error: dropped unfinished,
/// it stops the thread and the bytes not yet written are lost (as with a file left half
/// written, which dfr's writers delete).
#[derive(Debug)]
pub struct FileWriterThread<W: Writeback> {
    buffer: Vec<u8>,
    full: Option<SyncSender<Vec<u8>>>,
    empty: Receiver<Vec<u8>>,
    thread: Option<JoinHandle<io::Result<W>>>,
}

impl<W: Writeback> FileWriterThread<W> {
    /// Starts the thread `name` writing to `inner`, from its start (the writeback's offsets
    /// count from there).
    pub fn spawn(name: &str, mut inner: W) -> io::Result<Self> {
        let (full, chunks) = sync_channel::<Vec<u8>>(CHUNKS);
        let (emptied, empty) = sync_channel::<Vec<u8>>(CHUNKS + 1);
        let thread = std::thread::Builder::new().name(name.into()).spawn(move || {
            let mut written = 0u64;
            for mut chunk in chunks {
                inner.write_all(&chunk)?;
                inner.start_writeback(written, chunk.len() as u64);
                written += chunk.len() as u64;
                chunk.clear();
                // The writer may be gone, or have room enough: a chunk not taken back is freed.
                let _ = emptied.try_send(chunk);
            }
            inner.flush()?;
            Ok(inner)
        })?;
        Ok(FileWriterThread {
            buffer: Vec::with_capacity(CHUNK),
            full: Some(full),
            empty,
            thread: Some(thread),
        })
    }

    /// Hands the buffer to the thread, taking an emptied one back when there is one.
    fn hand_over(&mut self) -> io::Result<()> {
        if self.buffer.is_empty() {
            return Ok(());
        }
        let next = self.empty.try_recv().unwrap_or_else(|_| Vec::with_capacity(CHUNK));
        let chunk = std::mem::replace(&mut self.buffer, next);
        let sent = self.full.as_ref().is_some_and(|full| full.send(chunk).is_ok());
        if sent { Ok(()) } else { Err(self.stopped()) }
    }

    /// Tells the thread that nothing more comes and waits for it: `W`, flushed, when it wrote
    /// every chunk, else its error.
    fn join(&mut self) -> io::Result<W> {
        self.full = None;
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(io::Error::other("the file's writing thread panicked")),
            None => Err(io::Error::other("the file's writing thread stopped")),
        }
    }

    /// The thread's error, once it stopped on one (it stops only on an error or when told).
    fn stopped(&mut self) -> io::Error {
        self.join().err().unwrap_or_else(|| io::Error::other("the file's writing thread stopped"))
    }

    /// Writes what is left, waits for the thread and hands back `W`, flushed.
    pub fn finish(mut self) -> io::Result<W> {
        self.hand_over()?;
        self.join()
    }
}

impl<W: Writeback> Write for FileWriterThread<W> {
    fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
        if self.full.is_none() {
            return Err(io::Error::other("the file's writing thread stopped"));
        }
        self.buffer.extend_from_slice(bytes);
        if self.buffer.len() >= CHUNK {
            self.hand_over()?;
        }
        Ok(bytes.len())
    }

    /// Hands the gathered bytes to the thread; it does not wait for them to be written (see
    /// [`finish`](FileWriterThread::finish)).
    fn flush(&mut self) -> io::Result<()> {
        self.hand_over()
    }
}

impl<W: Writeback> Drop for FileWriterThread<W> {
    fn drop(&mut self) {
        let _ = self.join();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sink that fails once it holds `limit` bytes.
    struct Limited {
        bytes: Vec<u8>,
        limit: usize,
    }

    impl Writeback for Limited {}

    impl Write for Limited {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            if self.bytes.len() + b.len() > self.limit {
                return Err(io::Error::other("disk full"));
            }
            self.bytes.extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn every_byte_arrives_in_order_across_many_chunks() {
        let mut w = FileWriterThread::spawn("test-writer", Vec::new()).expect("thread");
        let mut expected = Vec::new();
        for i in 0..20_000u32 {
            let piece: Vec<u8> = (0..(i % 700)).map(|k| (i.wrapping_mul(31) ^ k) as u8).collect();
            w.write_all(&piece).expect("write");
            expected.extend_from_slice(&piece);
            if i % 1000 == 0 {
                w.flush().expect("flush");
            }
        }
        assert!(expected.len() > 3 * CHUNK);
        assert_eq!(w.finish().expect("finish"), expected);
    }

    #[test]
    fn a_hashed_sink_digests_every_byte_the_thread_wrote() {
        let mut w =
            FileWriterThread::spawn("test-writer", Hashed::new(Vec::new())).expect("thread");
        let piece: Vec<u8> = (0..CHUNK as u32 + 12_345).map(|k| (k % 251) as u8).collect();
        for _ in 0..3 {
            w.write_all(&piece).expect("write");
        }
        let (bytes, digest) = w.finish().expect("finish").finish();
        assert_eq!(bytes, piece.repeat(3));
        assert_eq!(digest.bytes, bytes.len() as u64);
        assert_eq!(digest.sha256, hex::encode(Sha256::digest(&bytes)));
    }

    #[test]
    fn an_error_of_the_sink_reaches_the_writer() {
        let sink = Limited { bytes: Vec::new(), limit: CHUNK + 10 };
        let mut w = FileWriterThread::spawn("test-writer", sink).expect("thread");
        let piece = vec![7u8; 4096];
        // The thread fails on its second chunk; the writer learns of it at a later hand-over
        // or at the end, never silently.
        let mut failed = None;
        for _ in 0..(CHUNK * 8 / piece.len()) {
            if let Err(e) = w.write_all(&piece) {
                failed = Some(e);
                break;
            }
        }
        let error = match failed {
            Some(e) => e,
            None => w.finish().err().expect("the sink's error"),
        };
        assert!(error.to_string().contains("disk full"), "{error}");
    }
}
