//! A key missing from a config file takes its current default, never a value that switches a
//! feature off: for every key of the controller's gains and estimator, and the sections a
//! scenario may leave out (sensors, supervisor), a config without it loads as the default;
//! a key without a default (the plant's) is an error that names it.

use host_hil::run::session::Scenario;
use serde_json::Value;

fn without(path: &[&str], key: &str) -> Value {
    let mut v = serde_json::to_value(Scenario::default()).unwrap();
    let mut obj = &mut v;
    for p in path {
        obj = obj.get_mut(*p).unwrap();
    }
    assert!(
        obj.as_object_mut().unwrap().remove(key).is_some(),
        "{path:?}.{key} is a key"
    );
    v
}

fn keys(path: &[&str]) -> Vec<String> {
    let v = serde_json::to_value(Scenario::default()).unwrap();
    let mut obj = &v;
    for p in path {
        obj = &obj[*p];
    }
    obj.as_object().unwrap().keys().cloned().collect()
}

#[test]
fn every_gain_and_estimator_key_missing_takes_its_default() {
    for path in [
        &["controller", "gains"][..],
        &["controller", "estimator"][..],
    ] {
        let all = keys(path);
        assert!(all.len() > 5, "{path:?}");
        for key in all {
            let v = without(path, &key);
            let s: Scenario =
                serde_json::from_value(v).unwrap_or_else(|e| panic!("{path:?}.{key} missing: {e}"));
            assert_eq!(s, Scenario::default(), "{path:?}.{key} missing");
        }
    }
}

#[test]
fn a_scenario_without_sensors_or_supervisor_has_the_defaults() {
    for (path, key) in [(&["plant"][..], "sensors"), (&[][..], "supervisor")] {
        let s: Scenario = serde_json::from_value(without(path, key)).unwrap();
        assert_eq!(s, Scenario::default(), "{key} missing");
    }
}

#[test]
fn a_missing_plant_key_is_an_error_naming_it() {
    let e = serde_json::from_value::<Scenario>(without(&["plant"], "km_nm_rad"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("km_nm_rad"), "{e}");
}
