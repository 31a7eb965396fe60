//! dfr's MiniRocket transform against aeon's: `aeon_reference.json` holds aeon 1.6.0's
//! `MiniRocket(n_kernels=420, random_state=1)` fitted on six 3-channel series of 40 readings
//! (made by `aeon_reference.py`, beside this file, which says how to run it) with its
//! parameters and the features it computed. With aeon's own dilations, channel choices and
//! biases, dfr's transform must give aeon's features; and dfr's dilations for the length must be
//! aeon's.

use dfr_plugin_minirocket::MiniRocket;
use dfr_plugin_minirocket::algorithm::fit_dilations;
use serde_json::Value;

fn list(v: &Value, key: &str) -> Vec<f64> {
    v[key].as_array().expect(key).iter().map(|x| x.as_f64().expect("a number")).collect()
}

fn counts(v: &Value, key: &str) -> Vec<usize> {
    list(v, key).into_iter().map(|x| x as usize).collect()
}

#[test]
fn the_transform_with_aeons_parameters_gives_aeons_features() {
    let reference: Value =
        serde_json::from_str(include_str!("aeon_reference.json")).expect("the reference JSON");
    let x = reference["X"].as_array().expect("X");
    let (channels, length) = (3, 40);
    let (dilations, per_dilation) = fit_dilations(length, 5, 32);
    assert_eq!(dilations, counts(&reference, "dilations"), "aeon's dilations for L = 40");
    assert_eq!(per_dilation, counts(&reference, "features_per_dilation"));
    let model = MiniRocket {
        length,
        channels,
        dilations,
        features_per_dilation: per_dilation,
        channel_counts: counts(&reference, "channel_counts"),
        channel_indices: counts(&reference, "channel_indices"),
        biases: list(&reference, "biases").into_iter().map(|b| b as f32).collect(),
    };
    model.validate().expect("aeon's parameters make a valid model");
    let expected = reference["features"].as_array().expect("features");
    for (series, want) in x.iter().zip(expected) {
        let flat: Vec<f32> = series
            .as_array()
            .expect("channels")
            .iter()
            .flat_map(|c| c.as_array().expect("readings").iter())
            .map(|v| v.as_f64().expect("a reading") as f32)
            .collect();
        let got = model.transform_one(&flat);
        let want: Vec<f64> =
            want.as_array().expect("row").iter().filter_map(Value::as_f64).collect();
        assert_eq!(got.len(), want.len());
        // The convolution sums in aeon's order (f32), so every PPV is aeon's to float32
        // precision (aeon's mean is a float32).
        for (k, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!((g - w).abs() < 1e-6, "feature {k}: {g} vs aeon's {w}");
        }
    }
}
