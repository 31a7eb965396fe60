//! The sorted summaries' writer on a thread of its own.
//!
//! In `dfr mine` one thread both summarises the streaming trends (the collector: one summary
//! per object and pair, the class accumulators) and writes them sorted (buffering, sorting,
//! spilling, merging, encoding) — and that thread was the run's critical path (docs/performance.md,
//! "The trend store"). [`BackgroundSummaryWriter`] is the collector's sink: it copies each
//! summary into a compact chunk (the four names in one string, the numbers beside them) and
//! hands full chunks to a [`SummaryWriter`] on a second thread, so that summarising and writing
//! overlap. The file written is the one the [`SummaryWriter`] writes: same rows, same order.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use dfr_core::trends::{ObjectTrendRef, ObjectTrendSink, TrendSummary};

use crate::{StoreError, SummaryWriter, WrittenSummaries};

/// Summaries per chunk handed to the writer's thread.
const CHUNK_ROWS: usize = 16 * 1024;

/// Chunks in flight: enough to keep the writer busy, few enough to keep memory small (each
/// chunk is about 1.5 MB).
const CHUNKS_IN_FLIGHT: usize = 4;

/// One summary in a chunk: where its object id, class and pair's names end in the chunk's text
/// (each starts where the previous ends), and its numbers.
#[derive(Debug)]
struct Row {
    ends: [usize; 4],
    summary: TrendSummary,
}

/// Summaries on their way to the writer.
#[derive(Debug, Default)]
struct Chunk {
    text: String,
    rows: Vec<Row>,
}

impl Chunk {
    fn with_capacity(rows: usize) -> Self {
        Chunk { text: String::with_capacity(rows * 24), rows: Vec::with_capacity(rows) }
    }

    fn push(&mut self, t: ObjectTrendRef<'_>) {
        let mut ends = [0; 4];
        for (end, name) in ends.iter_mut().zip([t.object_id, t.class, t.a, t.b]) {
            self.text.push_str(name);
            *end = self.text.len();
        }
        self.rows.push(Row { ends, summary: t.summary.clone() });
    }

    /// Pushes every summary of the chunk into `writer`, in order.
    fn write_into(&self, writer: &mut SummaryWriter) -> Result<(), StoreError> {
        let mut start = 0;
        for row in &self.rows {
            let mut names = [""; 4];
            for (name, &end) in names.iter_mut().zip(&row.ends) {
                *name = self.text.get(start..end).unwrap_or_default();
                start = end;
            }
            let [object_id, class, a, b] = names;
            writer.push(ObjectTrendRef { object_id, class, a, b, summary: &row.summary })?;
        }
        Ok(())
    }
}

/// What the collector's side sends: summaries, or word that they are complete (without it the
/// writer drops its output: a run that failed keeps no summaries).
#[derive(Debug)]
enum Message {
    Rows(Chunk),
    Finish,
}

/// A [`SummaryWriter`] running on its own thread, fed in chunks (see the module's note).
#[derive(Debug)]
pub struct BackgroundSummaryWriter {
    path: PathBuf,
    chunk: Chunk,
    to_writer: Option<SyncSender<Message>>,
    writer: Option<JoinHandle<Result<Option<WrittenSummaries>, StoreError>>>,
}

impl BackgroundSummaryWriter {
    /// A writer of `path` (nothing appears there until [`finish`](Self::finish)).
    pub fn create(path: &Path) -> Result<Self, StoreError> {
        let mut writer = SummaryWriter::create(path)?;
        let (to_writer, messages) = sync_channel::<Message>(CHUNKS_IN_FLIGHT);
        let work = move || -> Result<Option<WrittenSummaries>, StoreError> {
            let messages: Receiver<Message> = messages;
            for message in messages {
                match message {
                    Message::Rows(chunk) => chunk.write_into(&mut writer)?,
                    Message::Finish => return writer.finish().map(Some),
                }
            }
            // Dropped unfinished: the writer removes what it spilled and writes nothing.
            Ok(None)
        };
        let io = |source| StoreError::Io { path: path.to_path_buf(), source };
        let writer =
            std::thread::Builder::new().name("summaries-writer".into()).spawn(work).map_err(io)?;
        Ok(BackgroundSummaryWriter {
            path: path.to_path_buf(),
            chunk: Chunk::with_capacity(CHUNK_ROWS),
            to_writer: Some(to_writer),
            writer: Some(writer),
        })
    }

    /// Sends `message`; if the writer's thread has stopped, its error.
    fn send(&mut self, message: Message) -> Result<(), StoreError> {
        let sent = self.to_writer.as_ref().is_some_and(|to| to.send(message).is_ok());
        if sent {
            return Ok(());
        }
        Err(self.join().err().unwrap_or_else(|| self.stopped()))
    }

    /// The writer thread's outcome (once).
    fn join(&mut self) -> Result<Option<WrittenSummaries>, StoreError> {
        self.to_writer = None;
        match self.writer.take() {
            None => Ok(None),
            Some(handle) => handle.join().unwrap_or_else(|_| Err(self.stopped())),
        }
    }

    fn stopped(&self) -> StoreError {
        StoreError::Io {
            path: self.path.clone(),
            source: std::io::Error::other("the summaries' writer stopped"),
        }
    }

    /// Hands over the last summaries, and waits for the sorted file to be written.
    pub fn finish(mut self) -> Result<WrittenSummaries, StoreError> {
        let last = std::mem::take(&mut self.chunk);
        if !last.rows.is_empty() {
            self.send(Message::Rows(last))?;
        }
        self.send(Message::Finish)?;
        self.join()?.ok_or_else(|| self.stopped())
    }
}

impl ObjectTrendSink for BackgroundSummaryWriter {
    type Error = StoreError;

    fn accept(&mut self, trend: ObjectTrendRef<'_>) -> Result<(), StoreError> {
        self.chunk.push(trend);
        if self.chunk.rows.len() >= CHUNK_ROWS {
            let full = std::mem::replace(&mut self.chunk, Chunk::with_capacity(CHUNK_ROWS));
            self.send(Message::Rows(full))?;
        }
        Ok(())
    }
}

impl Drop for BackgroundSummaryWriter {
    /// Unfinished, the writer's thread is told nothing more comes and drops its output; it is
    /// waited for, so that no thread outlives the writer.
    fn drop(&mut self) {
        let _ = self.join();
    }
}

#[cfg(test)]
mod tests {
    use dfr_core::trends::ObjectTrend;

    use super::*;

    fn trends(n: usize) -> Vec<ObjectTrend> {
        (0..n)
            .map(|i| ObjectTrend {
                object_id: format!("o{}", i / 6),
                class: format!("c{}", i % 3),
                a: format!("s{}", i % 4),
                b: "z".into(),
                summary: TrendSummary::of(
                    &[Some((i % 7) as f64 - 3.0), Some(0.5), Some((i % 5) as f64)],
                    0.0,
                ),
            })
            .collect()
    }

    #[test]
    fn the_background_writer_writes_the_file_the_writer_writes() {
        let dir = tempfile::tempdir().expect("tempdir");
        let input = trends(3 * CHUNK_ROWS + 17);
        let direct = dir.path().join("direct.parquet");
        let mut writer = SummaryWriter::create(&direct).expect("writer");
        for t in &input {
            writer.push(t.as_ref()).expect("push");
        }
        writer.finish().expect("finish");
        let threaded = dir.path().join("threaded.parquet");
        let mut writer = BackgroundSummaryWriter::create(&threaded).expect("writer");
        for t in &input {
            writer.accept(t.as_ref()).expect("accept");
        }
        let written = writer.finish().expect("finish");
        assert_eq!(written.rows, input.len() as u64);
        let rows = |p: &Path| crate::read_object_summaries(p, &crate::TrendQuery::default());
        let (a, b) = (rows(&direct).expect("direct"), rows(&threaded).expect("threaded"));
        assert_eq!(a.len(), input.len());
        let key = |r: &crate::ObjectTrendRow| {
            (r.object_id.clone(), r.class.clone(), r.a.clone(), r.peak_t, r.local_peaks.clone())
        };
        assert!(a.iter().map(key).eq(b.iter().map(key)), "same rows in the same order");
    }

    #[test]
    fn a_background_writer_dropped_unfinished_leaves_nothing() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("s.parquet");
        let mut writer = BackgroundSummaryWriter::create(&path).expect("writer");
        for t in &trends(2 * CHUNK_ROWS) {
            writer.accept(t.as_ref()).expect("accept");
        }
        drop(writer);
        let left: Vec<_> = std::fs::read_dir(dir.path()).expect("dir").collect();
        assert!(left.is_empty(), "no file, no spill: {left:?}");
    }
}
