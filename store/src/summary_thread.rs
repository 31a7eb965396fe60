//! The summaries' writer as the collector's sink, with the work off the collector's thread.
//!
//! In `dfr mine` one thread summarises the streaming trends (the collector: one summary per
//! object and pair, the class accumulators), and before issue #17 a second thread buffered,
//! sorted, spilled and merged them, which was the run's critical path (docs/performance.md,
//! "The trend store"). Now the [`SummaryWriter`] itself keeps only a compact buffer on the
//! caller's thread (names as ids, the numbers in columns: a few stores a row) and sorts and
//! encodes each full buffer on a thread of its own while the next fills, so the collector hands
//! its summaries straight to it. [`BackgroundSummaryWriter`] is that writer under the name and
//! interface `dfr mine` uses; the file is the one the [`SummaryWriter`] writes.

use std::path::Path;

use dfr_core::trends::{ObjectTrendRef, ObjectTrendSink};

use crate::{StoreError, SummaryWriter, WrittenSummaries};

/// A [`SummaryWriter`] whose sorting and encoding run on a thread of its own (see the module's
/// note). Dropped unfinished, it leaves nothing behind.
#[derive(Debug)]
pub struct BackgroundSummaryWriter {
    writer: SummaryWriter,
}

impl BackgroundSummaryWriter {
    /// A writer of `path` (nothing appears there until [`finish`](Self::finish)).
    pub fn create(path: &Path) -> Result<Self, StoreError> {
        Ok(BackgroundSummaryWriter { writer: SummaryWriter::create(path)? })
    }

    /// Hands over the last summaries, and waits for the file to be written.
    pub fn finish(self) -> Result<WrittenSummaries, StoreError> {
        self.writer.finish()
    }
}

impl ObjectTrendSink for BackgroundSummaryWriter {
    type Error = StoreError;

    fn accept(&mut self, trend: ObjectTrendRef<'_>) -> Result<(), StoreError> {
        self.writer.push(trend)
    }
}

#[cfg(test)]
mod tests {
    use dfr_core::trends::{ObjectTrend, TrendSummary};

    use super::*;

    /// More than a chunk of the writer before issue #17, to cross buffer boundaries.
    const CHUNK_ROWS: usize = 16 * 1024;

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
