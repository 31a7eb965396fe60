//! An import's object rows staged in the catalog while its dataset file is written.
//!
//! The rows go to a temporary table of the import's own catalog connection
//! ([`STAGING_TABLE`]), on a thread of their own beside the encoding, and the commit copies them
//! into `objects` inside SQLite (`Workspace::import`): inserted after the file, the catalog's
//! rows of 100 000 objects were a third of an import.
//!
//! The rows are inserted through SQLite's own API, one prepared statement bound and stepped
//! per row inside one transaction of the temporary database, on the connection sqlx holds
//! (locked away from sqlx's worker meanwhile, as `dfr sql`'s authorizer does). Through sqlx,
//! every row's values were copied into owned arguments and every chunk of rows sent to the
//! connection's worker thread: about 0.1 s of CPU for 100 000 objects, against the
//! SQLite work itself.

use std::ffi::{CStr, c_int};
use std::marker::PhantomData;
use std::path::PathBuf;
use std::ptr::NonNull;

use libsqlite3_sys as ffi;
use sqlx::sqlite::LockedSqliteHandle;

use crate::StoreError;
use crate::dataset_file::{ObjectRow, ObjectStager};

/// The staging table of an import's object rows: a temporary table, private to the catalog
/// connection that holds it (no other process sees it, and filling it takes no lock of the
/// catalog), emptied before and after each import.
pub(crate) const STAGING_TABLE: &str = "CREATE TEMP TABLE IF NOT EXISTS dfr_import_objects (\
    position INTEGER PRIMARY KEY, object_id TEXT NOT NULL, label TEXT NOT NULL, split TEXT, \
    length INTEGER NOT NULL)";

/// Empties [`STAGING_TABLE`]: before an import (rows a failed one left on this connection)
/// and after it.
pub(crate) const CLEAR_STAGING: &str = "DELETE FROM temp.dfr_import_objects";

/// The statement that stages one row.
const STAGE_ROW: &CStr = c"INSERT INTO temp.dfr_import_objects \
    (position, object_id, label, split, length) VALUES (?1, ?2, ?3, ?4, ?5)";

/// Stages an import's object rows in [`STAGING_TABLE`] on a locked catalog connection
/// (`'h`: the lock's borrow), in one transaction of the connection's temporary database,
/// which [`CatalogStager::finish`] commits; dropped unfinished, it rolls the rows back.
pub(crate) struct CatalogStager<'h> {
    db: NonNull<ffi::sqlite3>,
    statement: NonNull<ffi::sqlite3_stmt>,
    catalog: PathBuf,
    /// Rows staged so far: the next row's position.
    staged: usize,
    /// Whether the staging transaction is still open.
    open: bool,
    locked: PhantomData<&'h mut ()>,
}

// SAFETY: the connection is opened by sqlx in SQLite's multi-thread mode (`SQLITE_OPEN_NOMUTEX`),
// in which one connection may be used from any thread, one thread at a time. For the stager's
// whole life (`'h`) it is locked away from sqlx's worker, and the stager is its only user: it
// is moved to, or borrowed by, one thread at a time.
unsafe impl Send for CatalogStager<'_> {}

impl<'h> CatalogStager<'h> {
    /// Opens the staging transaction on the locked connection `handle`, which holds
    /// [`STAGING_TABLE`], and prepares the row statement.
    pub(crate) fn begin(
        handle: &'h mut LockedSqliteHandle<'_>,
        catalog: PathBuf,
    ) -> Result<Self, StoreError> {
        let db = handle.as_raw_handle();
        let fail = |message: String| catalog_error(&catalog, message);
        execute(db, c"BEGIN").map_err(fail)?;
        let mut statement: *mut ffi::sqlite3_stmt = std::ptr::null_mut();
        // SAFETY: `db` is an open connection, locked for us; the SQL is NUL-terminated (-1: up
        // to the NUL); `statement` is an out-pointer.
        let rc = unsafe {
            ffi::sqlite3_prepare_v2(
                db.as_ptr(),
                STAGE_ROW.as_ptr(),
                -1,
                &mut statement,
                std::ptr::null_mut(),
            )
        };
        let Some(statement) = NonNull::new(statement).filter(|_| rc == ffi::SQLITE_OK) else {
            let message = last_error(db);
            // SAFETY: finalizing NULL or a statement once is allowed.
            unsafe { ffi::sqlite3_finalize(statement) };
            let _ = execute(db, c"ROLLBACK");
            return Err(fail(format!("could not prepare the staging of object rows: {message}")));
        };
        Ok(CatalogStager { db, statement, catalog, staged: 0, open: true, locked: PhantomData })
    }

    /// Commits the staged rows; returns how many there are.
    pub(crate) fn finish(mut self) -> Result<usize, StoreError> {
        let committed = execute(self.db, c"COMMIT");
        // A COMMIT that failed may leave the transaction open: dropping the stager rolls it
        // back, so that the connection goes back to the pool outside any transaction.
        self.open = committed.is_err();
        committed.map_err(|m| catalog_error(&self.catalog, m))?;
        Ok(self.staged)
    }

    /// Binds text (or NULL for `None`) to parameter `index`; SQLite copies it.
    fn bind_text(&self, index: c_int, text: Option<&str>) -> c_int {
        let statement = self.statement.as_ptr();
        match text {
            // SAFETY: `statement` is prepared; the bytes are valid for their length, and
            // SQLITE_TRANSIENT makes SQLite copy them before the call returns.
            Some(text) => unsafe {
                ffi::sqlite3_bind_text64(
                    statement,
                    index,
                    text.as_ptr().cast(),
                    text.len() as u64,
                    ffi::SQLITE_TRANSIENT(),
                    ffi::SQLITE_UTF8 as u8,
                )
            },
            // SAFETY: `statement` is prepared.
            None => unsafe { ffi::sqlite3_bind_null(statement, index) },
        }
    }

    /// Inserts one row at the next position.
    fn insert(&mut self, object: &ObjectRow) -> Result<(), StoreError> {
        let statement = self.statement.as_ptr();
        let (Ok(position), Ok(length)) = (i64::try_from(self.staged), i64::try_from(object.length))
        else {
            return Err(catalog_error(
                &self.catalog,
                "an object's position or length is out of range".into(),
            ));
        };
        // SAFETY: `statement` is prepared, on a connection locked for us; parameters 1–5 exist.
        let bound = unsafe {
            [
                ffi::sqlite3_bind_int64(statement, 1, position),
                self.bind_text(2, Some(&object.id)),
                self.bind_text(3, Some(&object.label)),
                self.bind_text(4, object.split.map(|s| s.as_str())),
                ffi::sqlite3_bind_int64(statement, 5, length),
            ]
        };
        // SAFETY: as above; the statement is reset after each step, done or not.
        let stepped = bound
            .iter()
            .all(|&rc| rc == ffi::SQLITE_OK)
            .then(|| unsafe { ffi::sqlite3_step(statement) });
        // SAFETY: as above.
        unsafe { ffi::sqlite3_reset(statement) };
        if stepped != Some(ffi::SQLITE_DONE) {
            let message = last_error(self.db);
            return Err(catalog_error(
                &self.catalog,
                format!("could not stage object '{}': {message}", object.id),
            ));
        }
        self.staged += 1;
        Ok(())
    }
}

impl ObjectStager for CatalogStager<'_> {
    fn stage(&mut self, rows: &[ObjectRow]) -> Result<(), StoreError> {
        rows.iter().try_for_each(|object| self.insert(object))
    }
}

impl Drop for CatalogStager<'_> {
    fn drop(&mut self) {
        // SAFETY: the statement was prepared on this connection and is finalized once.
        unsafe { ffi::sqlite3_finalize(self.statement.as_ptr()) };
        if self.open {
            // An import that stopped: its rows go; the next import empties the table anyway.
            let _ = execute(self.db, c"ROLLBACK");
        }
    }
}

/// Runs one statement without results on `db`; the error is SQLite's message.
fn execute(db: NonNull<ffi::sqlite3>, sql: &CStr) -> Result<(), String> {
    // SAFETY: `db` is an open connection, locked for us; `sql` is NUL-terminated; no callback.
    let rc = unsafe {
        ffi::sqlite3_exec(
            db.as_ptr(),
            sql.as_ptr(),
            None,
            std::ptr::null_mut(),
            std::ptr::null_mut(),
        )
    };
    if rc == ffi::SQLITE_OK { Ok(()) } else { Err(last_error(db)) }
}

/// The connection's last error message.
fn last_error(db: NonNull<ffi::sqlite3>) -> String {
    // SAFETY: `db` is an open connection; SQLite returns a NUL-terminated message it owns,
    // valid until the next call on the connection, copied here at once.
    let message = unsafe { ffi::sqlite3_errmsg(db.as_ptr()) };
    if message.is_null() {
        return "unknown SQLite error".into();
    }
    // SAFETY: as above.
    unsafe { CStr::from_ptr(message) }.to_string_lossy().into_owned()
}

fn catalog_error(catalog: &std::path::Path, message: String) -> StoreError {
    StoreError::Catalog { path: catalog.to_path_buf(), source: sqlx::Error::Protocol(message) }
}

#[cfg(test)]
mod tests {
    use dfr_core::Split;
    use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode};
    use sqlx::{Connection, SqliteConnection};

    use super::*;

    fn row(id: &str, split: Option<Split>, length: usize) -> ObjectRow {
        ObjectRow { id: id.into(), label: format!("{id}-label"), split, length }
    }

    async fn connect(path: &std::path::Path) -> SqliteConnection {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal);
        SqliteConnection::connect_with(&options).await.expect("a catalog connection")
    }

    /// A new catalog in a temporary folder, and a connection to it holding the staging table.
    async fn staging_catalog() -> (tempfile::TempDir, PathBuf, SqliteConnection) {
        let dir = tempfile::tempdir().expect("a temp dir");
        let catalog = dir.path().join("catalog.sqlite");
        let mut conn = connect(&catalog).await;
        sqlx::query(STAGING_TABLE).execute(&mut conn).await.expect("the staging table");
        (dir, catalog, conn)
    }

    async fn staged_rows(
        conn: &mut SqliteConnection,
    ) -> Vec<(i64, String, String, Option<String>, i64)> {
        sqlx::query_as("SELECT * FROM temp.dfr_import_objects ORDER BY position")
            .fetch_all(conn)
            .await
            .expect("the staged rows")
    }

    /// Every row lands at its position with its fields (a missing split as NULL), once
    /// committed; an unfinished stager leaves nothing; and another connection writes the
    /// catalog while rows are being staged (the staging takes no lock of it).
    #[tokio::test]
    async fn rows_are_staged_in_order_and_only_when_finished() {
        let (_dir, catalog, mut conn) = staging_catalog().await;
        let mut other = connect(&catalog).await;
        sqlx::query("CREATE TABLE t (x)").execute(&mut other).await.expect("a table");

        {
            let mut handle = conn.lock_handle().await.expect("the raw handle");
            let mut stager = CatalogStager::begin(&mut handle, catalog.clone()).expect("begun");
            stager.stage(&[row("a", None, 3), row("b", Some(Split::Test), 1)]).expect("staged");
            drop(stager);
        }
        assert!(staged_rows(&mut conn).await.is_empty(), "an unfinished stager rolls back");

        let staged = {
            let mut handle = conn.lock_handle().await.expect("the raw handle");
            let mut stager = CatalogStager::begin(&mut handle, catalog.clone()).expect("begun");
            stager.stage(&[row("a", None, 3), row("b", Some(Split::Test), 1)]).expect("staged");
            sqlx::query("INSERT INTO t VALUES (1)")
                .execute(&mut other)
                .await
                .expect("another connection writes meanwhile");
            stager.stage(&[row("c", Some(Split::Train), 7)]).expect("staged");
            stager.finish().expect("committed")
        };
        assert_eq!(staged, 3);
        let rows = staged_rows(&mut conn).await;
        assert_eq!(
            rows,
            vec![
                (0, "a".into(), "a-label".into(), None, 3),
                (1, "b".into(), "b-label".into(), Some("test".into()), 1),
                (2, "c".into(), "c-label".into(), Some("train".into()), 7),
            ]
        );
    }

    /// A row SQLite refuses fails the staging, naming the object.
    #[tokio::test]
    async fn a_refused_row_names_its_object() {
        let (_dir, catalog, mut conn) = staging_catalog().await;
        // A row where the second one staged goes: its position is taken.
        sqlx::query("INSERT INTO temp.dfr_import_objects VALUES (1, 'x', 'y', NULL, 1)")
            .execute(&mut conn)
            .await
            .expect("a row in the way");
        let mut handle = conn.lock_handle().await.expect("the raw handle");
        let mut stager = CatalogStager::begin(&mut handle, catalog.clone()).expect("begun");
        let e = stager.stage(&[row("a", None, 1), row("b", None, 1)]).expect_err("refused");
        let message = e.to_string();
        assert!(message.contains("could not stage object 'b'"), "{message}");
        assert!(message.contains("catalog.sqlite"), "{message}");
    }
}
