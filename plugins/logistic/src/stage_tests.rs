//! The stage through its Arrow tables.
