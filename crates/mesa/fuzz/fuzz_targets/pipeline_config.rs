//! Pipeline configuration parsing (`mesa match --config`, `mesa graph --config`): the whole
//! `{"graph": …, "matcher": …}` document, and each section alone (JSON; the graph section also
//! as TOML). Never panics; whatever is accepted validates and survives a JSON round trip
//! unchanged.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mesa::AreaMatcherConfig;
use mesa_area_graph::AreaGraphConfig;
use mesa_energy::MatcherConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = AreaMatcherConfig::from_json_str(text) {
        c.validate().expect("an accepted configuration validates");
        let again = serde_json::to_string(&c).expect("serialises");
        assert_eq!(
            AreaMatcherConfig::from_json_str(&again).expect("its own JSON parses"),
            c
        );
    }
    if let Ok(g) = AreaGraphConfig::from_json_str(text) {
        g.validate().expect("an accepted graph section validates");
        let again = serde_json::to_string(&g).expect("serialises");
        assert_eq!(AreaGraphConfig::from_json_str(&again).expect("parses"), g);
    }
    if let Ok(g) = AreaGraphConfig::from_toml_str(text) {
        g.validate()
            .expect("an accepted TOML graph section validates");
    }
    if let Ok(m) = MatcherConfig::from_json_str(text) {
        m.validate().expect("an accepted matcher section validates");
        let again = serde_json::to_string(&m).expect("serialises");
        assert_eq!(MatcherConfig::from_json_str(&again).expect("parses"), m);
    }
});
