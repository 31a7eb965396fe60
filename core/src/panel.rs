//! The panel data model. Its types live in the plugin SDK (`dfr_plugin_sdk::panel`), so that the
//! host and every plugin (the normaliser, a team's miner) read and write panels with the same
//! code; this module re-exports them and adds the dataset's content hash, which only the host
//! needs.

use sha2::{Digest, Sha256};

pub use dfr_plugin_sdk::panel::*;

/// A running SHA-256 over a dataset's content in a canonical form, independent of the file
/// format it came from: the sensors (names, kinds, states), then each object in order (id,
/// label, split, times, and every reading).
///
/// The canonical bytes are gathered in a buffer and handed to SHA-256 in large blocks: fed one
/// 8-byte value at a time, the hasher's own buffering cost more than the hashing. The digest is
/// the same either way.
#[derive(Debug, Clone)]
pub struct ContentHasher {
    hasher: Sha256,
    pending: Vec<u8>,
    /// Each sensor's states by name, for [`ContentHasher::update_rows`] (`None`: continuous).
    states: Vec<Option<std::collections::HashMap<String, u32>>>,
}

/// Bytes gathered before they are hashed.
const HASH_BLOCK: usize = 1 << 16;

impl ContentHasher {
    /// Starts a hash for a dataset with these sensors.
    pub fn new(sensors: &[SensorMeta]) -> Self {
        let mut pending = Vec::with_capacity(2 * HASH_BLOCK);
        pending.extend_from_slice(b"dfr-panel-v1");
        for sensor in sensors {
            push_str(&mut pending, &sensor.name);
            push_str(&mut pending, sensor.kind.name());
            if let Some(states) = sensor.kind.states() {
                pending.extend_from_slice(&(states.len() as u64).to_le_bytes());
                for state in states {
                    push_str(&mut pending, state);
                }
            }
        }
        let states = sensors
            .iter()
            .map(|s| {
                let states = s.kind.states()?;
                Some(states.iter().enumerate().map(|(i, s)| (s.clone(), i as u32)).collect())
            })
            .collect();
        ContentHasher { hasher: Sha256::new(), pending, states }
    }

    /// Adds one object.
    pub fn update(&mut self, object: &RecordedObject) {
        let p = &mut self.pending;
        push_str(p, &object.id);
        push_str(p, &object.label);
        push_str(p, object.split.map_or("", Split::as_str));
        p.extend_from_slice(&(object.t.len() as u64).to_le_bytes());
        p.reserve(8 * object.t.len() * (1 + object.series.len()));
        push_words(p, object.t.iter().map(|t| t.to_bits()));
        for series in &object.series {
            match series {
                Series::Continuous(v) => push_words(p, v.iter().map(|&x| reading_bits(x))),
                Series::Discrete(v) => {
                    p.extend(v.iter().flat_map(|x| x.map_or(u32::MAX, |i| i).to_le_bytes()))
                }
            }
        }
        if self.pending.len() >= HASH_BLOCK {
            self.hasher.update(&self.pending);
            self.pending.clear();
        }
    }

    /// Adds the objects of a panel batch ([`crate::sources::PanelRows`]), in order: the same
    /// digest as [`ContentHasher::update`] of each object as a [`RecordedObject`] (a reading the
    /// batch holds as null is a missing one, as a non-finite reading is in an object). Fails
    /// when the batch is not a panel of the hasher's sensors.
    pub fn update_rows(&mut self, rows: &crate::sources::PanelRows) -> Result<(), String> {
        use arrow::array::{Array, AsArray};
        use arrow::datatypes::Float64Type;

        let batch = &rows.batch;
        let sensors = batch.num_columns().saturating_sub(KEY_COLUMNS.len());
        if sensors != self.states.len() {
            return Err(format!(
                "a panel batch of {sensors} sensors for a hash of {}",
                self.states.len()
            ));
        }
        let t = batch.column(3).as_primitive_opt::<Float64Type>().ok_or("t is not Float64")?;
        let mut start = 0;
        for object in &rows.objects {
            let end = start + object.rows;
            if end > batch.num_rows() {
                return Err("the objects hold more rows than the batch".into());
            }
            let p = &mut self.pending;
            push_str(p, &object.id);
            push_str(p, &object.label);
            push_str(p, object.split.map_or("", Split::as_str));
            p.extend_from_slice(&(object.rows as u64).to_le_bytes());
            p.reserve(8 * object.rows * (1 + sensors));
            push_words(p, t.values()[start..end].iter().map(|t| t.to_bits()));
            for (s, states) in self.states.iter().enumerate() {
                let column = batch.column(KEY_COLUMNS.len() + s);
                match states {
                    None => {
                        let v = column
                            .as_primitive_opt::<Float64Type>()
                            .ok_or_else(|| format!("sensor column {s} is not Float64"))?;
                        let values = &v.values()[start..end];
                        let nulls = v.nulls();
                        match nulls {
                            None => push_words(p, values.iter().map(|&x| reading_bits(x))),
                            Some(n) => push_words(
                                p,
                                values.iter().enumerate().map(|(i, &x)| {
                                    if n.is_valid(start + i) { reading_bits(x) } else { u64::MAX }
                                }),
                            ),
                        }
                    }
                    Some(index) => {
                        let v = column
                            .as_string_opt::<i32>()
                            .ok_or_else(|| format!("sensor column {s} is not Utf8"))?;
                        for r in start..end {
                            let state = if v.is_null(r) {
                                u32::MAX
                            } else {
                                *index.get(v.value(r)).ok_or_else(|| {
                                    format!("sensor column {s} holds an undeclared state")
                                })?
                            };
                            p.extend_from_slice(&state.to_le_bytes());
                        }
                    }
                }
            }
            start = end;
            if self.pending.len() >= HASH_BLOCK {
                self.hasher.update(&self.pending);
                self.pending.clear();
            }
        }
        if start != batch.num_rows() {
            return Err("the objects hold fewer rows than the batch".into());
        }
        Ok(())
    }

    /// The hash as lowercase hex.
    pub fn finish(mut self) -> String {
        self.hasher.update(&self.pending);
        hex::encode(self.hasher.finalize())
    }
}

/// A continuous reading's canonical bits: a missing (non-finite) one is `u64::MAX`.
fn reading_bits(x: f64) -> u64 {
    if x.is_finite() { x.to_bits() } else { u64::MAX }
}

/// Appends each word's 8 little-endian bytes: the buffer grown once, then filled, rather than
/// appended to byte by byte.
fn push_words(p: &mut Vec<u8>, words: impl ExactSizeIterator<Item = u64>) {
    let at = p.len();
    p.resize(at + 8 * words.len(), 0);
    for (slot, word) in p[at..].chunks_exact_mut(8).zip(words) {
        slot.copy_from_slice(&word.to_le_bytes());
    }
}

fn push_str(p: &mut Vec<u8>, s: &str) {
    p.extend_from_slice(&(s.len() as u64).to_le_bytes());
    p.extend_from_slice(s.as_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;

    fn object(id: &str) -> RecordedObject {
        RecordedObject {
            id: id.into(),
            label: "lift".into(),
            split: Some(Split::Train),
            t: vec![0.0, 1.0, 2.0],
            series: vec![
                Series::Continuous(vec![1.0, f64::NAN, 3.0]),
                Series::Discrete(vec![Some(1), None, Some(0)]),
            ],
        }
    }

    fn sensors() -> Vec<SensorMeta> {
        vec![SensorMeta::continuous("height"), SensorMeta::discrete("gripper", ["open", "closed"])]
    }

    #[test]
    fn content_hash_sees_every_reading() {
        let mut a = ContentHasher::new(&sensors());
        a.update(&object("a"));
        let mut b = ContentHasher::new(&sensors());
        let mut changed = object("a");
        if let Series::Continuous(v) = &mut changed.series[0] {
            v[2] = 3.0000001;
        }
        b.update(&changed);
        let mut c = ContentHasher::new(&sensors());
        c.update(&object("a"));
        let (a, b, c) = (a.finish(), b.finish(), c.finish());
        assert_ne!(a, b);
        assert_eq!(a, c);
    }

    /// A panel batch hashes as its objects do, one by one: across batches, with missing
    /// readings and discrete states.
    #[test]
    fn a_panel_batch_hashes_as_its_objects() {
        let objects: Vec<RecordedObject> = (0..3000).map(|i| object(&format!("o{i}"))).collect();
        let mut by_object = ContentHasher::new(&sensors());
        let mut by_rows = ContentHasher::new(&sensors());
        for chunk in objects.chunks(700) {
            let mut builder = PanelBatchBuilder::new(&sensors());
            let mut spans = Vec::new();
            for o in chunk {
                by_object.update(o);
                builder.push(o);
                spans.push(crate::sources::ObjectSpan {
                    id: o.id.clone(),
                    label: o.label.clone(),
                    split: o.split,
                    rows: o.len(),
                });
            }
            let rows = crate::sources::PanelRows { batch: builder.finish(), objects: spans };
            by_rows.update_rows(&rows).expect("a panel of these sensors");
        }
        assert_eq!(by_rows.finish(), by_object.finish());
    }

    /// The digest is the canonical form's SHA-256, fed in any blocks: here against the form
    /// hashed value by value (as the workspaces' recorded hashes were taken), over enough
    /// objects to cross several of the buffer's blocks.
    #[test]
    fn content_hash_is_the_sha256_of_the_canonical_form() {
        let objects: Vec<RecordedObject> = (0..3000).map(|i| object(&format!("o{i}"))).collect();
        let mut buffered = ContentHasher::new(&sensors());
        let mut h = Sha256::new();
        h.update(b"dfr-panel-v1");
        let text = |h: &mut Sha256, s: &str| {
            h.update((s.len() as u64).to_le_bytes());
            h.update(s.as_bytes());
        };
        for s in sensors() {
            text(&mut h, &s.name);
            text(&mut h, s.kind.name());
            if let Some(states) = s.kind.states() {
                h.update((states.len() as u64).to_le_bytes());
                states.iter().for_each(|state| text(&mut h, state));
            }
        }
        for o in &objects {
            buffered.update(o);
            text(&mut h, &o.id);
            text(&mut h, &o.label);
            text(&mut h, o.split.map_or("", Split::as_str));
            h.update((o.t.len() as u64).to_le_bytes());
            o.t.iter().for_each(|t| h.update(t.to_bits().to_le_bytes()));
            for series in &o.series {
                match series {
                    Series::Continuous(v) => v.iter().for_each(|x| {
                        h.update(if x.is_finite() { x.to_bits() } else { u64::MAX }.to_le_bytes())
                    }),
                    Series::Discrete(v) => {
                        v.iter().for_each(|x| h.update(x.unwrap_or(u32::MAX).to_le_bytes()))
                    }
                }
            }
        }
        assert_eq!(buffered.finish(), hex::encode(h.finalize()));
    }
}
