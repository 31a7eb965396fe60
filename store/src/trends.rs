//! Mined trends' summaries: class-level trends in the catalog (indexed by run, peak and pair);
//! the object-level summaries are a sorted Parquet file beside the run's trends (see
//! [`crate::summaries`]).

use dfr_core::trends::ClassPairTrend;
use serde::Serialize;
use sqlx::Row;

use crate::{StoreError, Workspace};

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

impl Workspace {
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
