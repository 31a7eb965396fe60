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
        ContentHasher { hasher: Sha256::new(), pending }
    }

    /// Adds one object.
    pub fn update(&mut self, object: &RecordedObject) {
        let p = &mut self.pending;
        push_str(p, &object.id);
        push_str(p, &object.label);
        push_str(p, object.split.map_or("", Split::as_str));
        p.extend_from_slice(&(object.t.len() as u64).to_le_bytes());
        p.reserve(8 * object.t.len() * (1 + object.series.len()));
        p.extend(object.t.iter().flat_map(|t| t.to_bits().to_le_bytes()));
        for series in &object.series {
            match series {
                Series::Continuous(v) => p.extend(v.iter().flat_map(|x| {
                    let bits = if x.is_finite() { x.to_bits() } else { u64::MAX };
                    bits.to_le_bytes()
                })),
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

    /// The hash as lowercase hex.
    pub fn finish(mut self) -> String {
        self.hasher.update(&self.pending);
        hex::encode(self.hasher.finalize())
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
