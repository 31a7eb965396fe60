//! (stub, to be written)

use std::path::Path;

use crate::error::{Location, SourceError};
use crate::panel::{RecordedObject, SensorMeta};
use crate::sources::{ImportOptions, PanelSource};

/// (stub)
#[derive(Debug)]
pub struct ArffSource {
    sensors: Vec<SensorMeta>,
}

impl ArffSource {
    /// Opens and validates the file.
    pub fn open(path: &Path, _options: &ImportOptions) -> Result<Self, SourceError> {
        Err(SourceError::invalid(Location::file(path), "not implemented yet"))
    }
}

impl PanelSource for ArffSource {
    fn sensors(&self) -> &[SensorMeta] {
        &self.sensors
    }
    fn object_count(&self) -> Option<usize> {
        None
    }
    fn next_object(&mut self) -> Result<Option<RecordedObject>, SourceError> {
        Ok(None)
    }
    fn origin(&self) -> String {
        String::new()
    }
}
