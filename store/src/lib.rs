//! dfr's store: a workspace folder holding `catalog.sqlite` (the SQLite catalog, migrated with
//! sqlx) and Parquet files for datasets.
//!
//! Writes are atomic: a dataset's Parquet is written to a temporary file and renamed into place,
//! and its catalog rows go in one transaction, so a failed or killed import leaves no half
//! dataset visible.

mod catalog_stager;
mod dataset_file;
mod error;
mod file_writer_thread;
mod health;
mod output_path;
mod page_checksums;
mod panel_reader;
mod parallel_parquet;
mod read_only_sql;
mod runs;
pub mod summaries;
mod summary_thread;
mod table_file;
mod trends;
mod workspace;

pub use error::{OutputPathError, OutputProblem, StoreError, TrendQueryError};
pub use health::{Health, Problem, Recovered};
pub use output_path::{OutputFormat, check_output_file, check_output_folder};
pub use page_checksums::{CHECKSUMS_KEY, CheckedFile, FileDigest, open_checked};
pub use parallel_parquet::ParallelParquetWriter;
pub use read_only_sql::ALLOWED_FUNCTIONS;
pub use runs::{
    NewRun, PIPELINE_OUTPUT, PluginUse, RUN_CHAIN, RUN_SUMMARIES, RunListing, RunRecord, TrendsRun,
};
pub use summaries::{
    ObjectQuery, ScanStats, SummaryLayout, SummaryWriter, WrittenSummaries, query_object_summaries,
    read_object_summaries, write_object_summaries,
};
pub use summary_thread::BackgroundSummaryWriter;
pub use table_file::{
    StagedTable, TableFormat, stage_table_file, write_table_file, write_trends_file,
};
pub use trends::{ClassTrendRow, ObjectTrendRow, TrendQuery, TrendSummariser};
pub use workspace::{
    ClassCount, DatasetDetail, DatasetSummary, ImportOutcome, Workspace, check_dataset_name,
    open_panel_file,
};
