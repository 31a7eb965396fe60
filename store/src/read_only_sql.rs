//! `dfr sql`: one statement over the catalog that can only read, and never creates a file.
//!
//! Three guards, each enough on its own for the statements it knows:
//! 1. an authorizer (`sqlite3_set_authorizer`) that allows only reading tables, calling the
//!    functions on [`ALLOWED_FUNCTIONS`], the pragmas that only report, and transaction
//!    statements — so `ATTACH`, `CREATE`, `INSERT`, `UPDATE`, `DELETE`, `DROP`, `ALTER` and a
//!    pragma given a value are refused when the statement is compiled, before any file opens;
//! 2. `sqlite3_stmt_readonly` on every compiled statement, which refuses what the authorizer
//!    is never asked about (`VACUUM`, `VACUUM INTO`, `PRAGMA journal_mode`);
//! 3. `PRAGMA query_only`, which SQLite checks again when a statement runs.
//!
//! How it opens the catalog so that nothing is left behind: a catalog in WAL mode needs its
//! `-wal` and `-shm` files to be read. When both exist (another process has the catalog open),
//! the connection is opened read-only (`mode=ro`) and uses them as they are. When they do not,
//! a read-only connection would create both and, unable to take the write lock, never remove
//! them; so the connection is opened read-write (never creating the catalog) behind the guards
//! above, and as the last connection to close it removes the `-wal` and `-shm` it made, as
//! every dfr command does. `immutable=1` would create nothing, but it reads without locks, so
//! a checkpoint by another process in the middle of the query could hand it torn pages.

use std::ffi::{CStr, c_char, c_int, c_void};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Mutex;

use libsqlite3_sys as ffi;
use sqlx::sqlite::SqliteConnectOptions;
use sqlx::{Column, ConnectOptions, Connection, Row, SqliteConnection, TypeInfo, ValueRef};

use crate::StoreError;
use crate::workspace::{CATALOG_FILE, Workspace};

/// The SQL functions a `dfr sql` statement may call: SQLite's core, aggregate, window, date,
/// math and JSON functions. Everything else (`load_extension`, `fts3_tokenizer`, functions of
/// extensions) is refused.
#[rustfmt::skip]
pub const ALLOWED_FUNCTIONS: &[&str] = &[
    // core
    "abs", "changes", "char", "coalesce", "concat", "concat_ws", "format", "glob", "hex",
    "ifnull", "iif", "instr", "last_insert_rowid", "length", "like", "likelihood", "likely",
    "lower", "ltrim", "max", "min", "nullif", "octet_length", "printf", "quote", "random",
    "randomblob", "replace", "round", "rtrim", "sign", "soundex", "sqlite_compileoption_get",
    "sqlite_compileoption_used", "sqlite_offset", "sqlite_source_id", "sqlite_version", "substr",
    "substring", "total_changes", "trim", "typeof", "unhex", "unicode", "unlikely", "upper",
    "zeroblob",
    // aggregate
    "avg", "count", "group_concat", "string_agg", "sum", "total",
    // window
    "row_number", "rank", "dense_rank", "percent_rank", "cume_dist", "ntile", "lag", "lead",
    "first_value", "last_value", "nth_value",
    // date and time
    "date", "time", "datetime", "julianday", "unixepoch", "strftime", "timediff",
    "current_date", "current_time", "current_timestamp",
    // math
    "acos", "acosh", "asin", "asinh", "atan", "atan2", "atanh", "ceil", "ceiling", "cos",
    "cosh", "degrees", "exp", "floor", "ln", "log", "log10", "log2", "mod", "pi", "pow",
    "power", "radians", "sin", "sinh", "sqrt", "tan", "tanh", "trunc",
    // JSON (the `->` and `->>` operators are functions too)
    "->", "->>", "json", "jsonb", "json_array", "jsonb_array", "json_array_length",
    "json_error_position", "json_extract", "jsonb_extract", "json_insert", "jsonb_insert",
    "json_object", "jsonb_object", "json_patch", "jsonb_patch", "json_pretty", "json_quote",
    "json_remove", "jsonb_remove", "json_replace", "jsonb_replace", "json_set", "jsonb_set",
    "json_type", "json_valid", "json_group_array", "jsonb_group_array", "json_group_object",
    "jsonb_group_object",
];

/// Pragmas that only report, whatever their argument (a table or index name).
const REPORTING_PRAGMAS: &[&str] = &[
    "table_info",
    "table_xinfo",
    "table_list",
    "index_list",
    "index_info",
    "index_xinfo",
    "foreign_key_list",
    "foreign_key_check",
    "integrity_check",
    "quick_check",
];

/// Pragmas that report when given no value (and change something when given one).
const QUERY_PRAGMAS: &[&str] = &[
    "application_id",
    "collation_list",
    "compile_options",
    "data_version",
    "database_list",
    "encoding",
    "freelist_count",
    "function_list",
    "module_list",
    "page_count",
    "page_size",
    "pragma_list",
    "schema_version",
    "user_version",
];

/// What the authorizer refused first, shared with the callback (which may run on sqlx's worker
/// thread).
#[derive(Debug, Default)]
struct Refusals {
    first: Mutex<Option<String>>,
}

impl Refusals {
    fn record(&self, reason: String) {
        if let Ok(mut first) = self.first.lock()
            && first.is_none()
        {
            *first = Some(reason);
        }
    }

    fn take(&self) -> Option<String> {
        self.first.lock().ok().and_then(|mut f| f.take())
    }
}

/// A C string argument of the authorizer, or "" for NULL.
///
/// # Safety
/// `p` is NULL or a NUL-terminated string valid for the call.
unsafe fn arg(p: *const c_char) -> String {
    if p.is_null() {
        String::new()
    } else {
        // SAFETY: per the contract above.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

/// Whether `table` is SQLite's schema table (which CREATE, DROP and ALTER write first).
fn is_schema_table(table: &str) -> bool {
    ["sqlite_master", "sqlite_schema", "sqlite_temp_master", "sqlite_temp_schema"]
        .iter()
        .any(|t| t.eq_ignore_ascii_case(table))
}

/// Whether an action is a read, and if not, how to name it in the refusal.
fn judge(action: c_int, a: &str, b: &str) -> Result<(), String> {
    let on = |what: &str, kind: &str| format!("{what} {kind} '{a}'");
    match action {
        ffi::SQLITE_SELECT
        | ffi::SQLITE_READ
        | ffi::SQLITE_RECURSIVE
        | ffi::SQLITE_TRANSACTION
        | ffi::SQLITE_SAVEPOINT => Ok(()),
        ffi::SQLITE_FUNCTION => {
            if ALLOWED_FUNCTIONS.iter().any(|f| f.eq_ignore_ascii_case(b)) {
                Ok(())
            } else {
                Err(format!("the function {b}() is not one dfr sql allows"))
            }
        }
        ffi::SQLITE_PRAGMA => {
            let reports = REPORTING_PRAGMAS.iter().any(|p| p.eq_ignore_ascii_case(a));
            let queries = b.is_empty() && QUERY_PRAGMAS.iter().any(|p| p.eq_ignore_ascii_case(a));
            if reports || queries {
                Ok(())
            } else if b.is_empty() {
                Err(format!("PRAGMA {a} is not one that only reports"))
            } else {
                Err(format!("PRAGMA {a} = {b} would change the connection or the catalog"))
            }
        }
        ffi::SQLITE_ATTACH => Err(format!("ATTACH '{a}' would open another database file")),
        ffi::SQLITE_DETACH => Err(format!("DETACH {a}")),
        ffi::SQLITE_INSERT | ffi::SQLITE_UPDATE | ffi::SQLITE_DELETE if is_schema_table(a) => {
            Err(format!("it would change the catalog's schema (table '{a}')"))
        }
        ffi::SQLITE_INSERT => Err(on("INSERT into", "table")),
        ffi::SQLITE_UPDATE => Err(format!("UPDATE of table '{a}'")),
        ffi::SQLITE_DELETE => Err(on("DELETE from", "table")),
        ffi::SQLITE_CREATE_TABLE | ffi::SQLITE_CREATE_TEMP_TABLE | ffi::SQLITE_CREATE_VTABLE => {
            Err(on("CREATE", "table"))
        }
        ffi::SQLITE_CREATE_INDEX | ffi::SQLITE_CREATE_TEMP_INDEX => Err(on("CREATE", "index")),
        ffi::SQLITE_CREATE_VIEW | ffi::SQLITE_CREATE_TEMP_VIEW => Err(on("CREATE", "view")),
        ffi::SQLITE_CREATE_TRIGGER | ffi::SQLITE_CREATE_TEMP_TRIGGER => {
            Err(on("CREATE", "trigger"))
        }
        ffi::SQLITE_DROP_TABLE | ffi::SQLITE_DROP_TEMP_TABLE | ffi::SQLITE_DROP_VTABLE => {
            Err(on("DROP", "table"))
        }
        ffi::SQLITE_DROP_INDEX | ffi::SQLITE_DROP_TEMP_INDEX => Err(on("DROP", "index")),
        ffi::SQLITE_DROP_VIEW | ffi::SQLITE_DROP_TEMP_VIEW => Err(on("DROP", "view")),
        ffi::SQLITE_DROP_TRIGGER | ffi::SQLITE_DROP_TEMP_TRIGGER => Err(on("DROP", "trigger")),
        ffi::SQLITE_ALTER_TABLE => Err(format!("ALTER TABLE '{b}'")),
        ffi::SQLITE_REINDEX => Err("REINDEX".into()),
        ffi::SQLITE_ANALYZE => Err("ANALYZE".into()),
        other => Err(format!("SQLite action {other}")),
    }
}

/// The authorizer SQLite calls while compiling a statement: allows reads, denies the rest and
/// records why. It cannot unwind into C: the work runs under `catch_unwind`, and a panic denies.
unsafe extern "C" fn authorize(
    user: *mut c_void,
    action: c_int,
    a: *const c_char,
    b: *const c_char,
    _database: *const c_char,
    _trigger: *const c_char,
) -> c_int {
    let verdict = std::panic::catch_unwind(|| {
        // SAFETY: SQLite passes NULL or NUL-terminated strings valid for this call.
        let (a, b) = unsafe { (arg(a), arg(b)) };
        let verdict = judge(action, &a, &b);
        if let Err(reason) = &verdict
            && !user.is_null()
        {
            // SAFETY: `user` is the `Refusals` installed with this callback, which outlives
            // the connection's use of it (see `with_authorizer`).
            unsafe { &*user.cast::<Refusals>() }.record(reason.clone());
        }
        verdict.is_ok()
    });
    match verdict {
        Ok(true) => ffi::SQLITE_OK,
        _ => ffi::SQLITE_DENY,
    }
}

/// Installs (`Some`) or removes (`None`) the authorizer on the connection.
async fn set_authorizer(
    conn: &mut SqliteConnection,
    refusals: Option<&Refusals>,
) -> Result<(), sqlx::Error> {
    let mut handle = conn.lock_handle().await?;
    let db = handle.as_raw_handle().as_ptr();
    let (callback, user) = match refusals {
        Some(r) => (
            Some(authorize as unsafe extern "C" fn(_, _, _, _, _, _) -> _),
            std::ptr::from_ref(r).cast_mut().cast::<c_void>(),
        ),
        None => (None, std::ptr::null_mut()),
    };
    // SAFETY: `db` is the open connection, locked for us; `user` is NULL or a live `Refusals`.
    let rc = unsafe { ffi::sqlite3_set_authorizer(db, callback, user) };
    if rc == ffi::SQLITE_OK {
        Ok(())
    } else {
        Err(sqlx::Error::Protocol(format!("sqlite3_set_authorizer returned {rc}")))
    }
}

/// Compiles every statement of `sql` (the authorizer runs) without running any, and refuses
/// the text unless it is exactly one statement that SQLite says does not write.
async fn check_statements(
    conn: &mut SqliteConnection,
    sql: &str,
    refusals: &Refusals,
) -> Result<Result<(), String>, sqlx::Error> {
    let mut handle = conn.lock_handle().await?;
    let db = handle.as_raw_handle().as_ptr();
    let bytes = sql.as_bytes();
    let mut offset = 0usize;
    let mut statements = 0usize;
    while offset < bytes.len() {
        let rest = &bytes[offset..];
        let Ok(len) = c_int::try_from(rest.len()) else {
            return Ok(Err("the statement is too long".into()));
        };
        let mut stmt: *mut ffi::sqlite3_stmt = std::ptr::null_mut();
        let mut tail: *const c_char = std::ptr::null();
        // SAFETY: `rest` is valid for `len` bytes; `stmt` and `tail` are out-pointers; the
        // connection is locked for us.
        let rc =
            unsafe { ffi::sqlite3_prepare_v2(db, rest.as_ptr().cast(), len, &mut stmt, &mut tail) };
        if let Some(reason) = refusals.take() {
            // SAFETY: finalizing NULL is a no-op; a statement is finalized once.
            unsafe { ffi::sqlite3_finalize(stmt) };
            return Ok(Err(reason));
        }
        if rc != ffi::SQLITE_OK {
            // SAFETY: as above.
            unsafe { ffi::sqlite3_finalize(stmt) };
            // A first statement that does not compile is left to sqlx, which reports SQLite's
            // error as it does for every query (it will not compile there either: nothing
            // before it ran); after a first statement, the text holds more than one.
            return Ok(match statements {
                0 => Ok(()),
                n => Err(format!("it takes one statement at a time ({} given)", n + 1)),
            });
        }
        if !stmt.is_null() {
            statements += 1;
            // SAFETY: `stmt` is a compiled statement.
            let writes = unsafe { ffi::sqlite3_stmt_readonly(stmt) } == 0;
            // SAFETY: as above.
            unsafe { ffi::sqlite3_finalize(stmt) };
            if writes {
                let head = String::from_utf8_lossy(rest);
                let word = head.split_whitespace().next().unwrap_or("the statement");
                return Ok(Err(format!("{} writes to a database file", word.to_uppercase())));
            }
        }
        let consumed = if tail.is_null() {
            rest.len()
        } else {
            (tail as usize).saturating_sub(rest.as_ptr() as usize).min(rest.len())
        };
        if consumed == 0 {
            break;
        }
        offset += consumed;
    }
    Ok(match statements {
        0 => Err("there is no statement to run".into()),
        1 => Ok(()),
        n => Err(format!("it takes one statement at a time ({n} given)")),
    })
}

/// Reads the rows of `sql` as column names and JSON values.
async fn fetch(
    conn: &mut SqliteConnection,
    sql: &str,
) -> Result<(Vec<String>, Vec<Vec<serde_json::Value>>), sqlx::Error> {
    let rows = sqlx::query(sql).fetch_all(&mut *conn).await?;
    let columns: Vec<String> = rows
        .first()
        .map(|r| r.columns().iter().map(|c| c.name().to_string()).collect())
        .unwrap_or_default();
    let values = rows
        .iter()
        .map(|r| {
            (0..r.columns().len())
                .map(|i| {
                    let raw = r.try_get_raw(i).ok();
                    let kind = raw.as_ref().map(|v| v.type_info().name().to_string());
                    if raw.as_ref().is_none_or(|v| v.is_null()) {
                        return serde_json::Value::Null;
                    }
                    match kind.as_deref() {
                        Some("INTEGER") => {
                            r.try_get::<i64, _>(i).map(Into::into).unwrap_or_default()
                        }
                        Some("REAL") => r.try_get::<f64, _>(i).map(Into::into).unwrap_or_default(),
                        Some("BLOB") => r
                            .try_get::<Vec<u8>, _>(i)
                            .map(|b| format!("<{} bytes>", b.len()).into())
                            .unwrap_or_default(),
                        _ => r.try_get::<String, _>(i).map(Into::into).unwrap_or_default(),
                    }
                })
                .collect()
        })
        .collect();
    Ok((columns, values))
}

/// The catalog's WAL companions, which exist while some connection has it open.
fn wal_files(path: &Path) -> [PathBuf; 2] {
    let with = |suffix: &str| {
        let mut p = path.as_os_str().to_owned();
        p.push(suffix);
        PathBuf::from(p)
    };
    [with("-wal"), with("-shm")]
}

impl Workspace {
    /// Runs one read-only SQL statement over the catalog (see the module's documentation for
    /// how it is kept from writing anything). Returns the column names and the rows as JSON
    /// values; a statement that would write is a [`StoreError::SqlRefused`] saying what it
    /// would have done, and nothing has run.
    pub async fn read_only_query(
        root: &Path,
        sql: &str,
    ) -> Result<(Vec<String>, Vec<Vec<serde_json::Value>>), StoreError> {
        let path = root.join(CATALOG_FILE);
        let err = |source| StoreError::Catalog { path: path.clone(), source };
        if !path.is_file() {
            return Err(StoreError::Io {
                path: path.clone(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no catalog here"),
            });
        }
        if sql.contains('\0') {
            return Err(StoreError::SqlRefused { reason: "the text holds a NUL character".into() });
        }
        let shared = wal_files(&path).iter().all(|p| p.exists());
        let mut conn = SqliteConnectOptions::from_str("sqlite:")
            .map_err(err)?
            .filename(&path)
            .create_if_missing(false)
            .read_only(shared)
            .pragma("query_only", "ON")
            .connect()
            .await
            .map_err(err)?;
        let refusals = Box::new(Refusals::default());
        if let Err(e) = set_authorizer(&mut conn, Some(&refusals)).await {
            let _ = conn.close().await;
            return Err(err(e));
        }
        let result = match check_statements(&mut conn, sql, &refusals).await {
            Ok(Ok(())) => fetch(&mut conn, sql).await.map_err(|e| match refusals.take() {
                Some(reason) => StoreError::SqlRefused { reason },
                None => err(e),
            }),
            Ok(Err(reason)) => Err(StoreError::SqlRefused { reason }),
            Err(e) => Err(err(e)),
        };
        if set_authorizer(&mut conn, None).await.is_err() {
            // The callback may still be installed: keep what it points to alive.
            std::mem::forget(refusals);
        }
        let _ = conn.close().await;
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_reads_pass_the_judge() {
        assert!(judge(ffi::SQLITE_SELECT, "", "").is_ok());
        assert!(judge(ffi::SQLITE_READ, "runs", "id").is_ok());
        assert!(judge(ffi::SQLITE_FUNCTION, "", "COUNT").is_ok());
        assert!(judge(ffi::SQLITE_PRAGMA, "integrity_check", "").is_ok());
        assert!(judge(ffi::SQLITE_PRAGMA, "table_info", "runs").is_ok());
        assert!(judge(ffi::SQLITE_PRAGMA, "user_version", "").is_ok());
        assert!(judge(ffi::SQLITE_PRAGMA, "journal_mode", "").is_err());
        let e = judge(ffi::SQLITE_INSERT, "sqlite_master", "").expect_err("CREATE");
        assert!(e.contains("schema"), "{e}");
        let e = judge(ffi::SQLITE_PRAGMA, "journal_mode", "DELETE").expect_err("a write");
        assert!(e.contains("journal_mode = DELETE"), "{e}");
        let e = judge(ffi::SQLITE_FUNCTION, "", "load_extension").expect_err("refused");
        assert!(e.contains("load_extension()"), "{e}");
        let e = judge(ffi::SQLITE_ATTACH, "y.db", "").expect_err("refused");
        assert!(e.contains("ATTACH 'y.db'"), "{e}");
        assert!(judge(ffi::SQLITE_INSERT, "runs", "").is_err());
    }
}
