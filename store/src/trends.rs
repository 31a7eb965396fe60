//! Mined trends' summaries: class-level trends in the catalog (indexed by run, peak and pair);
//! the object-level summaries are a sorted Parquet file beside the run's trends (see
//! [`crate::summaries`]).

use std::path::Path;

use arrow::array::RecordBatch;
use dfr_core::trends::{ClassPairTrend, TrendCollector};
use serde::Serialize;
use sqlx::Row;

use crate::error::TrendQueryError;
use crate::{StoreError, SummaryWriter, Workspace};

/// A class-level trend as stored.
#[derive(Debug, Clone, Serialize)]
pub struct ClassTrendRow {
    /// The class.
    pub class: String,
    /// First sensor.
    pub a: String,
    /// Second sensor.
    pub b: String,
    /// Peak t of the mean trend.
    pub peak_t: Option<i64>,
    /// The mean trend's value at its peak.
    pub peak_value: Option<f64>,
    /// Share of the class's objects peaking at the same t.
    pub support: f64,
    /// Objects of the class.
    pub objects: i64,
    /// The mean trend.
    pub mean_trend: Vec<Option<f64>>,
}

/// An object-level summary as stored.
#[derive(Debug, Clone, Serialize)]
pub struct ObjectTrendRow {
    /// The object.
    pub object_id: String,
    /// Its class.
    pub class: String,
    /// First sensor.
    pub a: String,
    /// Second sensor.
    pub b: String,
    /// Its peak t.
    pub peak_t: Option<i64>,
    /// dFr at the peak.
    pub peak_value: Option<f64>,
    /// Mean dFr.
    pub mean: Option<f64>,
    /// Largest |dFr|.
    pub max_abs: Option<f64>,
    /// Standard deviation of dFr.
    pub std: Option<f64>,
    /// Local peaks (1-based t, in time order): |dFr| above both neighbours'.
    pub local_peaks: Vec<i64>,
}

/// What a trends query asks for (every field optional).
#[derive(Debug, Clone, Default)]
pub struct TrendQuery {
    /// Trends peaking at this t.
    pub peak_at: Option<i64>,
    /// Only this pair (in either order).
    pub pair: Option<(String, String)>,
    /// Only this class.
    pub class: Option<String>,
    /// At least this support (class level).
    pub min_support: Option<f64>,
    /// The K strongest by |peak value|.
    pub top: Option<usize>,
}

/// Summarises a trends table (`object_id, label, split, a, b, t, dfr`, rows grouped by object)
/// as it streams past, into what `dfr trends` and `dfr plot` read: object-level summaries in
/// `summaries.parquet` and class-level trends in the catalog. The mining thread of `dfr mine`
/// does the same with the same [`TrendCollector`] and [`SummaryWriter`]; this is the form a run
/// of any pipeline whose output is trends uses (and a run stored without them, later).
#[derive(Debug)]
pub struct TrendSummariser {
    collector: TrendCollector<SummaryWriter>,
}

impl TrendSummariser {
    /// A summariser writing object summaries to `summaries` (nothing appears there until
    /// [`finish`](Self::finish)).
    pub fn create(summaries: &Path) -> Result<Self, StoreError> {
        Ok(TrendSummariser {
            collector: TrendCollector::new(0.0, SummaryWriter::create(summaries)?),
        })
    }

    /// Observes one batch of the trends table.
    pub fn observe(&mut self, batch: &RecordBatch) -> Result<(), arrow::error::ArrowError> {
        self.collector.observe(batch)
    }

    /// The objects seen so far.
    pub fn objects(&self) -> u64 {
        self.collector.objects()
    }

    /// Stores run `run`'s class-level trends (one transaction), then commits the summaries
    /// file: a run whose `summaries.parquet` exists has its class trends too. Returns the
    /// objects summarised.
    pub async fn finish(self, ws: &Workspace, run: i64) -> Result<u64, StoreError> {
        let objects = self.collector.objects();
        let (summaries, classes) = self.collector.finish()?;
        ws.save_class_trends(run, &classes).await?;
        summaries.finish()?;
        Ok(objects)
    }
}

impl Workspace {
    /// Builds the summaries of the trends table `trends` of run `run` (written to `summaries`),
    /// for a run stored without them.
    pub(crate) async fn summarise_trends_file(
        &self,
        run: i64,
        trends: &Path,
        summaries: &Path,
    ) -> Result<u64, StoreError> {
        let arrow = |e: arrow::error::ArrowError| StoreError::Io {
            path: trends.to_path_buf(),
            source: std::io::Error::other(e.to_string()),
        };
        let mut summariser = TrendSummariser::create(summaries)?;
        for batch in crate::open_panel_file(trends)? {
            summariser.observe(&batch.map_err(arrow)?).map_err(arrow)?;
        }
        summariser.finish(self, run).await
    }

    /// Checks that run `run` has what `q` asks for — its class, both sensors of its pair as a
    /// pair, a `peak_at` within t = 1 … T−1 — so that a mistyped name is an error listing what
    /// the run has rather than an empty answer. A valid question with no answer passes.
    pub async fn check_trend_query(&self, run: i64, q: &TrendQuery) -> Result<(), StoreError> {
        let err = self.catalog_error();
        let problem = |problem| StoreError::Query { run, problem };
        if let Some(class) = &q.class {
            let found: Option<i64> = sqlx::query_scalar(
                "SELECT 1 FROM class_trends WHERE run_id = ? AND class = ? LIMIT 1",
            )
            .bind(run)
            .bind(class)
            .fetch_optional(self.pool())
            .await
            .map_err(&err)?;
            if found.is_none() {
                let classes = sqlx::query_scalar(
                    "SELECT DISTINCT class FROM class_trends WHERE run_id = ? ORDER BY class",
                )
                .bind(run)
                .fetch_all(self.pool())
                .await
                .map_err(&err)?;
                return Err(problem(TrendQueryError::UnknownClass {
                    class: class.clone(),
                    classes,
                }));
            }
        }
        if let Some((a, b)) = &q.pair {
            let found: Option<i64> = sqlx::query_scalar(
                "SELECT 1 FROM class_trends WHERE run_id = ? AND a IN (?, ?) AND b IN (?, ?) \
                 LIMIT 1",
            )
            .bind(run)
            .bind(a)
            .bind(b)
            .bind(a)
            .bind(b)
            .fetch_optional(self.pool())
            .await
            .map_err(&err)?;
            if found.is_none() || a == b {
                let sensors: Vec<String> = sqlx::query_scalar(
                    "SELECT a FROM class_trends WHERE run_id = ? UNION \
                     SELECT b FROM class_trends WHERE run_id = ? ORDER BY 1",
                )
                .bind(run)
                .bind(run)
                .fetch_all(self.pool())
                .await
                .map_err(&err)?;
                if let Some(sensor) = [a, b].into_iter().find(|s| !sensors.contains(s)) {
                    let sensor = sensor.clone();
                    return Err(problem(TrendQueryError::UnknownSensor { sensor, sensors }));
                }
                let pairs = sqlx::query_scalar(
                    "SELECT DISTINCT a || ',' || b FROM class_trends WHERE run_id = ? ORDER BY 1",
                )
                .bind(run)
                .fetch_all(self.pool())
                .await
                .map_err(&err)?;
                return Err(problem(TrendQueryError::UnknownPair {
                    a: a.clone(),
                    b: b.clone(),
                    pairs,
                }));
            }
        }
        if let Some(t) = q.peak_at {
            // The mean trends hold t = 1 … T−1; the longest is the run's range.
            let last: Option<i64> = sqlx::query_scalar(
                "SELECT max(json_array_length(mean_trend)) FROM class_trends WHERE run_id = ?",
            )
            .bind(run)
            .fetch_one(self.pool())
            .await
            .map_err(&err)?;
            let last = last.unwrap_or(0);
            if t < 1 || t > last {
                return Err(problem(TrendQueryError::PeakOutOfRange { t, last }));
            }
        }
        Ok(())
    }

    /// Stores a run's class-level trends (one transaction).
    pub async fn save_class_trends(
        &self,
        run: i64,
        trends: &[ClassPairTrend],
    ) -> Result<(), StoreError> {
        let err = self.catalog_error();
        let mut tx = self.pool().begin_with("BEGIN IMMEDIATE").await.map_err(&err)?;
        for t in trends {
            sqlx::query(
                "INSERT OR REPLACE INTO class_trends (run_id, class, a, b, peak_t, peak_value, \
                 support, objects, mean_trend) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(run)
            .bind(&t.class)
            .bind(&t.a)
            .bind(&t.b)
            .bind(t.trend.peak_t.map(|p| p as i64))
            .bind(t.trend.peak_value)
            .bind(t.trend.support)
            .bind(t.trend.objects as i64)
            .bind(serde_json::to_string(&t.trend.mean).unwrap_or_else(|_| "[]".into()))
            .execute(&mut *tx)
            .await
            .map_err(&err)?;
        }
        tx.commit().await.map_err(&err)
    }

    /// A run's class-level trends matching `q`, strongest |peak value| first.
    pub async fn class_trends(
        &self,
        run: i64,
        q: &TrendQuery,
    ) -> Result<Vec<ClassTrendRow>, StoreError> {
        let sql = class_trends_sql(q, "");
        let query = bind_class_query(sqlx::query(&sql), run, q);
        let rows = query.fetch_all(self.pool()).await.map_err(self.catalog_error())?;
        rows.iter()
            .map(|r| {
                let mean: String = r.try_get("mean_trend")?;
                Ok(ClassTrendRow {
                    class: r.try_get("class")?,
                    a: r.try_get("a")?,
                    b: r.try_get("b")?,
                    peak_t: r.try_get("peak_t")?,
                    peak_value: r.try_get("peak_value")?,
                    support: r.try_get("support")?,
                    objects: r.try_get("objects")?,
                    mean_trend: serde_json::from_str(&mean).unwrap_or_default(),
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(self.catalog_error())
    }

    /// SQLite's plan for [`class_trends`](Self::class_trends)`(run, q)` (`EXPLAIN QUERY PLAN`,
    /// one line per step), to check that the indexes serve each kind of query.
    pub async fn class_trends_plan(
        &self,
        run: i64,
        q: &TrendQuery,
    ) -> Result<Vec<String>, StoreError> {
        let sql = class_trends_sql(q, "EXPLAIN QUERY PLAN ");
        let rows = bind_class_query(sqlx::query(&sql), run, q)
            .fetch_all(self.pool())
            .await
            .map_err(self.catalog_error())?;
        rows.iter()
            .map(|r| r.try_get::<String, _>("detail"))
            .collect::<Result<_, sqlx::Error>>()
            .map_err(self.catalog_error())
    }
}

/// The SQL of a class-level query, after `prefix` (empty, or `EXPLAIN QUERY PLAN `).
///
/// Every filter is an equality on an indexed column, so an index serves it: `--peak-at` (with or
/// without `--class`) uses `class_trends_by_peak (run_id, peak_t, class)`, `--class` the primary
/// key `(run_id, class, a, b)`, and `--pair` `class_trends_by_pair (run_id, a, b)` — written as
/// `a IN (x, y) AND b IN (x, y)`, which SQLite answers with index lookups (an `OR` of the two
/// orders is not), and which matches exactly the pair in either order because a stored pair's
/// sensors always differ. The order (strongest first) is a sort of the matching rows only.
fn class_trends_sql(q: &TrendQuery, prefix: &str) -> String {
    let mut sql = format!(
        "{prefix}SELECT class, a, b, peak_t, peak_value, support, objects, mean_trend \
         FROM class_trends WHERE run_id = ?"
    );
    if q.peak_at.is_some() {
        sql.push_str(" AND peak_t = ?");
    }
    if q.class.is_some() {
        sql.push_str(" AND class = ?");
    }
    if q.pair.is_some() {
        sql.push_str(" AND a IN (?, ?) AND b IN (?, ?)");
    }
    if q.min_support.is_some() {
        sql.push_str(" AND support >= ?");
    }
    sql.push_str(" ORDER BY abs(peak_value) DESC, class, a, b");
    if q.top.is_some() {
        sql.push_str(" LIMIT ?");
    }
    sql
}

/// Binds the parameters of [`class_trends_sql`] in order.
fn bind_class_query<'q>(
    mut query: sqlx::query::Query<'q, sqlx::Sqlite, sqlx::sqlite::SqliteArguments<'q>>,
    run: i64,
    q: &'q TrendQuery,
) -> sqlx::query::Query<'q, sqlx::Sqlite, sqlx::sqlite::SqliteArguments<'q>> {
    query = query.bind(run);
    if let Some(t) = q.peak_at {
        query = query.bind(t);
    }
    if let Some(c) = &q.class {
        query = query.bind(c);
    }
    if let Some((a, b)) = &q.pair {
        query = query.bind(a).bind(b).bind(a).bind(b);
    }
    if let Some(s) = q.min_support {
        query = query.bind(s);
    }
    if let Some(k) = q.top {
        query = query.bind(k as i64);
    }
    query
}

#[cfg(test)]
mod tests {
    use dfr_core::trends::ClassTrend;
    use serde_json::json;

    use super::*;
    use crate::NewRun;

    /// A workspace with one mining run whose class trends are 3 classes × 6 pairs.
    async fn workspace(dir: &std::path::Path) -> (Workspace, i64) {
        let ws = Workspace::open_or_create(dir).await.expect("workspace");
        let run = ws
            .start_run(&NewRun {
                kind: "mine",
                dataset: "d",
                dataset_hash: "h",
                parameters: &json!({}),
                plugins: &json!([]),
                pipeline: None,
                seed: None,
            })
            .await
            .expect("run");
        let sensors = ["s0", "s1", "s2", "s3"];
        let mut trends = Vec::new();
        for (c, class) in ["x", "y", "z"].iter().enumerate() {
            for i in 0..sensors.len() {
                for j in i + 1..sensors.len() {
                    let peak = (c + i + j) % 3 + 1;
                    let value = (c * 10 + i * 3 + j) as f64 / 100.0 - 0.2;
                    trends.push(ClassPairTrend {
                        class: class.to_string(),
                        a: sensors[j].into(), // a after b in name order: pairs keep column order
                        b: sensors[i].into(),
                        trend: ClassTrend {
                            mean: vec![Some(value); 3],
                            peak_t: Some(peak),
                            peak_value: Some(value),
                            support: 0.5,
                            objects: 4,
                        },
                    });
                }
            }
        }
        ws.save_class_trends(run, &trends).await.expect("saves");
        (ws, run)
    }

    #[tokio::test]
    async fn class_queries_filter_and_order_as_asked() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (ws, run) = workspace(dir.path()).await;
        let pair = |a: &str, b: &str| Some((a.to_string(), b.to_string()));
        let q = TrendQuery { pair: pair("s1", "s3"), ..TrendQuery::default() };
        let rows = ws.class_trends(run, &q).await.expect("query");
        assert_eq!(rows.len(), 3, "the pair in every class");
        assert!(rows.iter().all(|r| (r.a.as_str(), r.b.as_str()) == ("s3", "s1")));
        let q = TrendQuery { pair: pair("s3", "s1"), ..TrendQuery::default() };
        assert_eq!(ws.class_trends(run, &q).await.expect("query").len(), 3, "either order");
        let q = TrendQuery { pair: pair("s1", "s1"), ..TrendQuery::default() };
        assert!(ws.class_trends(run, &q).await.expect("query").is_empty());
        let q = TrendQuery {
            class: Some("y".into()),
            peak_at: Some(2),
            top: Some(2),
            ..TrendQuery::default()
        };
        let rows = ws.class_trends(run, &q).await.expect("query");
        assert!(!rows.is_empty() && rows.len() <= 2);
        assert!(rows.iter().all(|r| r.class == "y" && r.peak_t == Some(2)));
        let strength = |r: &ClassTrendRow| r.peak_value.map_or(0.0, f64::abs);
        assert!(rows.windows(2).all(|w| strength(&w[0]) >= strength(&w[1])), "strongest first");
        ws.close().await;
    }

    #[tokio::test]
    async fn a_query_for_what_the_run_lacks_is_a_typed_error_listing_what_it_has() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (ws, run) = workspace(dir.path()).await;
        let check = async |q: TrendQuery| match ws.check_trend_query(run, &q).await {
            Ok(()) => None,
            Err(StoreError::Query { run: r, problem }) if r == run => Some(problem),
            Err(other) => panic!("{other}"),
        };
        let pair = |a: &str, b: &str| Some((a.to_string(), b.to_string()));
        let q = TrendQuery { class: Some("w".into()), ..TrendQuery::default() };
        let classes = vec!["x".to_string(), "y".into(), "z".into()];
        assert_eq!(
            check(q).await,
            Some(TrendQueryError::UnknownClass { class: "w".into(), classes })
        );
        let q = TrendQuery { pair: pair("s1", "s9"), ..TrendQuery::default() };
        let Some(TrendQueryError::UnknownSensor { sensor, sensors }) = check(q).await else {
            panic!("an unknown sensor")
        };
        assert_eq!((sensor.as_str(), sensors.len()), ("s9", 4));
        let q = TrendQuery { pair: pair("s2", "s2"), ..TrendQuery::default() };
        let Some(TrendQueryError::UnknownPair { pairs, .. }) = check(q).await else {
            panic!("a pair of one sensor")
        };
        assert_eq!(pairs.len(), 6);
        for t in [0, 4, 60] {
            let q = TrendQuery { peak_at: Some(t), ..TrendQuery::default() };
            assert_eq!(check(q).await, Some(TrendQueryError::PeakOutOfRange { t, last: 3 }));
        }
        // Valid questions pass, whether or not anything matches them.
        let q = TrendQuery {
            class: Some("y".into()),
            pair: pair("s0", "s3"),
            peak_at: Some(3),
            ..TrendQuery::default()
        };
        assert_eq!(check(q).await, None);
        let text = TrendQueryError::UnknownPair {
            a: "a".into(),
            b: "b".into(),
            pairs: (0..25).map(|i| format!("p{i},q")).collect(),
        }
        .to_string();
        assert!(text.ends_with("p9,q, … (25 in all))"), "{text}");
        ws.close().await;
    }

    #[tokio::test]
    async fn an_index_serves_every_class_level_filter() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (ws, run) = workspace(dir.path()).await;
        let pair = Some(("s1".to_string(), "s3".to_string()));
        let cases = [
            (TrendQuery { peak_at: Some(6), ..TrendQuery::default() }, "class_trends_by_peak"),
            (TrendQuery { pair: pair.clone(), ..TrendQuery::default() }, "class_trends_by_pair"),
            (TrendQuery { class: Some("x".into()), ..TrendQuery::default() }, "INDEX"),
            (
                TrendQuery {
                    class: Some("x".into()),
                    peak_at: Some(6),
                    top: Some(10),
                    ..TrendQuery::default()
                },
                "class_trends_by_peak",
            ),
        ];
        for (q, index) in &cases {
            let plan = ws.class_trends_plan(run, q).await.expect("plan");
            let text = plan.join(" | ");
            assert!(
                text.contains(index) && text.contains("run_id=?"),
                "{q:?} should search {index}: {text}"
            );
        }
        ws.close().await;
    }
}
