//! The panel data model. Its types live in the plugin SDK (`dfr_plugin_sdk::panel`), so that the
//! host and every plugin (the normaliser, a team's miner) read and write panels with the same
//! code; this module re-exports them and adds the dataset's content hash, which only the host
//! needs.

use sha2::{Digest, Sha256};

pub use dfr_plugin_sdk::panel::*;

/// A running SHA-256 over a dataset's content in a canonical form, independent of the file
/// format it came from: the sensors (names, kinds, states), then each object in order (id,
/// label, split, times, and every reading).
#[derive(Debug, Clone)]
pub struct ContentHasher {
    hasher: Sha256,
}

impl ContentHasher {
    /// Starts a hash for a dataset with these sensors.
    pub fn new(sensors: &[SensorMeta]) -> Self {
        let mut hasher = Sha256::new();
        hasher.update(b"dfr-panel-v1");
        for sensor in sensors {
            hash_str(&mut hasher, &sensor.name);
            hash_str(&mut hasher, sensor.kind.name());
            if let Some(states) = sensor.kind.states() {
                hasher.update((states.len() as u64).to_le_bytes());
                for state in states {
                    hash_str(&mut hasher, state);
                }
            }
        }
        ContentHasher { hasher }
    }

    /// Adds one object.
    pub fn update(&mut self, object: &RecordedObject) {
        let h = &mut self.hasher;
        hash_str(h, &object.id);
        hash_str(h, &object.label);
        hash_str(h, object.split.map_or("", Split::as_str));
        h.update((object.t.len() as u64).to_le_bytes());
        for t in &object.t {
            h.update(t.to_bits().to_le_bytes());
        }
        for series in &object.series {
            match series {
                Series::Continuous(v) => {
                    for x in v {
                        let bits = if x.is_finite() { x.to_bits() } else { u64::MAX };
                        h.update(bits.to_le_bytes());
                    }
                }
                Series::Discrete(v) => {
                    for x in v {
                        h.update(x.map_or(u32::MAX, |i| i).to_le_bytes());
                    }
                }
            }
        }
    }

    /// The hash as lowercase hex.
    pub fn finish(self) -> String {
        hex::encode(self.hasher.finalize())
    }
}

fn hash_str(h: &mut Sha256, s: &str) {
    h.update((s.len() as u64).to_le_bytes());
    h.update(s.as_bytes());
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
}
