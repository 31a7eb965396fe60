//! Mined trends' summaries: class-level trends in the catalog (indexed by run, peak and pair),
//! object-level summaries as a Parquet file beside the run's trends.

use std::path::Path;
use std::sync::Arc;

use arrow::array::{
    Array, AsArray, Float64Array, Float64Builder, Int64Array, Int64Builder, RecordBatch,
    StringArray, StringBuilder,
};
use arrow::datatypes::{DataType, Field, Float64Type, Int64Type, Schema};
use dfr_core::trends::{ClassPairTrend, ObjectTrend};
use serde::Serialize;
use sqlx::Row;

use crate::{StoreError, Workspace, open_panel_file, write_table_file};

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

impl TrendQuery {
    fn pair_matches(&self, a: &str, b: &str) -> bool {
        self.pair.as_ref().is_none_or(|(x, y)| (x == a && y == b) || (x == b && y == a))
    }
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
        let mut sql = String::from(
            "SELECT class, a, b, peak_t, peak_value, support, objects, mean_trend FROM class_trends \
             WHERE run_id = ?",
        );
        if q.peak_at.is_some() {
            sql.push_str(" AND peak_t = ?");
        }
        if q.class.is_some() {
            sql.push_str(" AND class = ?");
        }
        if q.pair.is_some() {
            sql.push_str(" AND ((a = ? AND b = ?) OR (a = ? AND b = ?))");
        }
        if q.min_support.is_some() {
            sql.push_str(" AND support >= ?");
        }
        sql.push_str(" ORDER BY abs(peak_value) DESC, class, a, b");
        if q.top.is_some() {
            sql.push_str(" LIMIT ?");
        }
        let mut query = sqlx::query(&sql).bind(run);
        if let Some(t) = q.peak_at {
            query = query.bind(t);
        }
        if let Some(c) = &q.class {
            query = query.bind(c);
        }
        if let Some((a, b)) = &q.pair {
            query = query.bind(a).bind(b).bind(b).bind(a);
        }
        if let Some(s) = q.min_support {
            query = query.bind(s);
        }
        if let Some(k) = q.top {
            query = query.bind(k as i64);
        }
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
}

fn summaries_schema() -> Arc<Schema> {
    Arc::new(Schema::new(vec![
        Field::new("object_id", DataType::Utf8, false),
        Field::new("class", DataType::Utf8, false),
        Field::new("a", DataType::Utf8, false),
        Field::new("b", DataType::Utf8, false),
        Field::new("peak_t", DataType::Int64, true),
        Field::new("peak_value", DataType::Float64, true),
        Field::new("mean", DataType::Float64, true),
        Field::new("max_abs", DataType::Float64, true),
        Field::new("std", DataType::Float64, true),
    ]))
}

/// Writes object-level summaries as Parquet (atomically).
pub fn write_object_summaries(path: &Path, rows: &[ObjectTrend]) -> Result<u64, StoreError> {
    let mut id = StringBuilder::new();
    let mut class = StringBuilder::new();
    let mut a = StringBuilder::new();
    let mut b = StringBuilder::new();
    let mut peak_t = Int64Builder::new();
    let (mut peak_value, mut mean, mut max_abs, mut std) = (
        Float64Builder::new(),
        Float64Builder::new(),
        Float64Builder::new(),
        Float64Builder::new(),
    );
    for r in rows {
        id.append_value(&r.object_id);
        class.append_value(&r.class);
        a.append_value(&r.a);
        b.append_value(&r.b);
        peak_t.append_option(r.summary.peak_t.map(|t| t as i64));
        peak_value.append_option(r.summary.peak_value);
        mean.append_option(r.summary.mean);
        max_abs.append_option(r.summary.max_abs);
        std.append_option(r.summary.std);
    }
    let schema = summaries_schema();
    let batch = RecordBatch::try_new(
        schema.clone(),
        vec![
            Arc::new(id.finish()),
            Arc::new(class.finish()),
            Arc::new(a.finish()),
            Arc::new(b.finish()),
            Arc::new(peak_t.finish()),
            Arc::new(peak_value.finish()),
            Arc::new(mean.finish()),
            Arc::new(max_abs.finish()),
            Arc::new(std.finish()),
        ],
    )
    .map_err(|e| StoreError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    })?;
    let mut reader = arrow::array::RecordBatchIterator::new([Ok(batch)], schema);
    write_table_file(path, &mut reader)
}

/// Reads object-level summaries matching `q` (top: strongest |peak value| first).
pub fn read_object_summaries(
    path: &Path,
    q: &TrendQuery,
) -> Result<Vec<ObjectTrendRow>, StoreError> {
    let mut out = Vec::new();
    for batch in open_panel_file(path)? {
        let batch = batch.map_err(|e| StoreError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(e.to_string()),
        })?;
        let s = |i: usize| batch.column(i).as_string::<i32>().clone();
        let (id, class, a, b): (StringArray, StringArray, StringArray, StringArray) =
            (s(0), s(1), s(2), s(3));
        let peak_t: Int64Array = batch.column(4).as_primitive::<Int64Type>().clone();
        let f =
            |i: usize| -> Float64Array { batch.column(i).as_primitive::<Float64Type>().clone() };
        let (pv, mean, max_abs, std) = (f(5), f(6), f(7), f(8));
        let opt = |c: &Float64Array, r: usize| (!c.is_null(r)).then(|| c.value(r));
        for r in 0..batch.num_rows() {
            let t = (!peak_t.is_null(r)).then(|| peak_t.value(r));
            if q.peak_at.is_some() && q.peak_at != t {
                continue;
            }
            if q.class.as_deref().is_some_and(|c| c != class.value(r))
                || !q.pair_matches(a.value(r), b.value(r))
            {
                continue;
            }
            out.push(ObjectTrendRow {
                object_id: id.value(r).to_string(),
                class: class.value(r).to_string(),
                a: a.value(r).to_string(),
                b: b.value(r).to_string(),
                peak_t: t,
                peak_value: opt(&pv, r),
                mean: opt(&mean, r),
                max_abs: opt(&max_abs, r),
                std: opt(&std, r),
            });
        }
    }
    if let Some(k) = q.top {
        out.sort_by(|x, y| y.max_abs.unwrap_or(0.0).total_cmp(&x.max_abs.unwrap_or(0.0)));
        out.truncate(k);
    }
    Ok(out)
}
