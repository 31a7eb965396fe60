//! The stage through its Arrow tables: fit on the train rows, predictions as the MLP writes
//! them, the state round trip, and refused inputs.
