//! The match file against its JSON Schema (`docs/mesa-matches-1.schema.json`): what
//! [`mesa::MatchFile`] writes validates, broken files do not, and the schema names exactly the
//! fields the type writes (so the two cannot drift apart).
//!
//! The validator covers the keywords the schema uses (`type`, `required`, `properties`,
//! `additionalProperties`, `items`, `minItems`, `maxItems`, `enum`, `const`, `minimum`,
//! `maximum`, local `$ref`); an unknown keyword fails the test.

use std::collections::BTreeSet;
use std::path::Path;

use mesa::{Directions, ImageAreaMatch, ImageInfo, MatchFile, PairStats, PointsInfo};
use mesa_core::BoxF;
use serde_json::Value;

fn schema() -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/mesa-matches-1.schema.json");
    let text = std::fs::read_to_string(&path).expect("the schema file is in docs/");
    serde_json::from_str(&text).expect("the schema is JSON")
}

/// The errors of `value` against `schema` (`root` resolves `$ref`s), as JSON-pointer-ish paths.
fn validate(value: &Value, schema: &Value, root: &Value, at: &str, errors: &mut Vec<String>) {
    let Some(rules) = schema.as_object() else {
        errors.push(format!("{at}: schema is not an object"));
        return;
    };
    for (key, rule) in rules {
        let fail = |errors: &mut Vec<String>, what: String| errors.push(format!("{at}: {what}"));
        match key.as_str() {
            "$schema" | "$id" | "title" | "description" | "$defs" => {}
            "$ref" => {
                let name = rule
                    .as_str()
                    .and_then(|r| r.strip_prefix("#/$defs/"))
                    .expect("local $ref");
                validate(value, &root["$defs"][name], root, at, errors);
            }
            "type" => {
                let ok = match rule.as_str().expect("type name") {
                    "object" => value.is_object(),
                    "array" => value.is_array(),
                    "string" => value.is_string(),
                    "number" => value.is_number(),
                    "integer" => value.is_u64() || value.is_i64(),
                    other => panic!("type {other} not supported by this validator"),
                };
                if !ok {
                    fail(errors, format!("expected {rule}, got {value}"));
                }
            }
            "const" if value != rule => fail(errors, format!("expected {rule}, got {value}")),
            "enum" if !rule.as_array().is_some_and(|a| a.contains(value)) => {
                fail(errors, format!("{value} is not one of {rule}"))
            }
            "minimum"
                if value
                    .as_f64()
                    .is_some_and(|v| v < rule.as_f64().unwrap_or(0.0)) =>
            {
                fail(errors, format!("{value} < {rule}"))
            }
            "maximum"
                if value
                    .as_f64()
                    .is_some_and(|v| v > rule.as_f64().unwrap_or(0.0)) =>
            {
                fail(errors, format!("{value} > {rule}"))
            }
            "minItems" | "maxItems" => {
                let (n, bound) = (value.as_array().map_or(0, Vec::len), rule.as_u64());
                let bad = match key.as_str() {
                    "minItems" => bound.is_some_and(|b| (n as u64) < b),
                    _ => bound.is_some_and(|b| (n as u64) > b),
                };
                if value.is_array() && bad {
                    fail(errors, format!("{n} items, {key} {rule}"));
                }
            }
            "required" => {
                for name in rule.as_array().into_iter().flatten() {
                    let name = name.as_str().expect("required names");
                    if value.is_object() && value.get(name).is_none() {
                        fail(errors, format!("missing required {name}"));
                    }
                }
            }
            "properties" => {
                for (name, sub) in rule.as_object().into_iter().flatten() {
                    if let Some(v) = value.get(name) {
                        validate(v, sub, root, &format!("{at}/{name}"), errors);
                    }
                }
            }
            "additionalProperties" => {
                let known: BTreeSet<&str> = rules
                    .get("properties")
                    .and_then(Value::as_object)
                    .map(|p| p.keys().map(String::as_str).collect())
                    .unwrap_or_default();
                for (name, v) in value.as_object().into_iter().flatten() {
                    if known.contains(name.as_str()) {
                        continue;
                    }
                    match rule {
                        Value::Bool(false) => fail(errors, format!("unknown key {name}")),
                        sub => validate(v, sub, root, &format!("{at}/{name}"), errors),
                    }
                }
            }
            "items" => {
                for (i, v) in value.as_array().into_iter().flatten().enumerate() {
                    validate(v, rule, root, &format!("{at}/{i}"), errors);
                }
            }
            "const" | "enum" | "minimum" | "maximum" => {}
            other => panic!("keyword {other} not supported by this validator"),
        }
    }
}

fn errors_of(value: &Value) -> Vec<String> {
    let schema = schema();
    let mut errors = Vec::new();
    validate(value, &schema, &schema, "", &mut errors);
    errors
}

/// A match file with every optional field set.
fn full() -> MatchFile {
    let info = |path: &str| ImageInfo {
        path: path.into(),
        width: 640,
        height: 480,
    };
    let mut stats = PairStats {
        nodes0: 30,
        nodes1: 28,
        sources0: 9,
        sources1: 8,
        similarity_calls: 120,
        similarity_batches: 17,
        pruned: 40,
        matrix_size: 840,
        forward_matches: 4,
        backward_matches: 5,
        reason: Some("example".into()),
        ..PairStats::default()
    };
    stats.add_stage_ms("graphs", 2.0);
    let mut f = MatchFile::new(
        info("/a.png"),
        info("/b.png"),
        "auto:combined",
        vec![ImageAreaMatch {
            box0: BoxF::new(0.0, 0.0, 100.0, 80.0),
            box1: BoxF::new(10.0, 5.0, 120.0, 90.0),
            energy: 0.2,
            similarity: 0.8,
            directions: Directions::Forward,
        }],
        stats,
    );
    f.correspondences = Some(vec![[1.0, 2.0, 3.0, 4.0, 0.9]]);
    f.points = Some(PointsInfo {
        cover0: 0.3,
        cover1: 0.4,
        global_matches: 0,
        area_matches: 1,
        rejected_areas: vec![],
        unjudged_areas: vec![1],
        collected_matches: 12,
        skipped_areas: vec![0],
    });
    f.batch_key = Some("0123456789abcdef".into());
    f
}

#[test]
fn written_files_validate() {
    let full = serde_json::to_value(full()).unwrap();
    assert_eq!(errors_of(&full), Vec::<String>::new());
    let mut minimal = self::full();
    minimal.correspondences = None;
    minimal.points = None;
    minimal.batch_key = None;
    minimal.stats.reason = None;
    minimal.matches.clear();
    let minimal = serde_json::to_value(minimal).unwrap();
    assert_eq!(errors_of(&minimal), Vec::<String>::new());
}

/// A change that breaks a valid match file.
type Mutation = Box<dyn Fn(&mut Value)>;

#[test]
fn broken_files_do_not_validate() {
    let base = serde_json::to_value(full()).unwrap();
    let cases: Vec<(&str, Mutation)> = vec![
        (
            "format",
            Box::new(|v| v["format"] = "mesa-matches/0".into()),
        ),
        (
            "missing",
            Box::new(|v| drop(v.as_object_mut().unwrap().remove("stats"))),
        ),
        ("unknown", Box::new(|v| v["extra"] = 1.into())),
        (
            "box",
            Box::new(|v| v["matches"][0]["box0"] = serde_json::json!([1, 2, 3])),
        ),
        (
            "enum",
            Box::new(|v| v["matches"][0]["directions"] = "sideways".into()),
        ),
        (
            "range",
            Box::new(|v| v["matches"][0]["similarity"] = 1.5.into()),
        ),
        ("integer", Box::new(|v| v["stats"]["nodes0"] = 1.5.into())),
        (
            "timing",
            Box::new(|v| v["stats"]["timings_ms"]["total"] = "fast".into()),
        ),
        (
            "row",
            Box::new(|v| v["correspondences"][0] = serde_json::json!([1, 2, 3, 4])),
        ),
    ];
    for (name, mutate) in cases {
        let mut v = base.clone();
        mutate(&mut v);
        assert!(!errors_of(&v).is_empty(), "{name}: accepted {v}");
    }
}

/// The keys of every object the schema describes equal the keys the type writes.
#[test]
fn schema_names_exactly_the_written_fields() {
    let schema = schema();
    let written = serde_json::to_value(full()).unwrap();
    let keys = |v: &Value| -> BTreeSet<String> { v.as_object().unwrap().keys().cloned().collect() };
    let described = |s: &Value| keys(&s["properties"]);
    assert_eq!(described(&schema), keys(&written));
    assert_eq!(
        described(&schema["$defs"]["image"]),
        keys(&written["image0"])
    );
    assert_eq!(
        described(&schema["$defs"]["match"]),
        keys(&written["matches"][0])
    );
    assert_eq!(
        described(&schema["$defs"]["stats"]),
        keys(&written["stats"])
    );
    assert_eq!(
        described(&schema["$defs"]["points"]),
        keys(&written["points"])
    );
    // What the schema requires is what the type always writes.
    let mut minimal = full();
    minimal.correspondences = None;
    minimal.points = None;
    minimal.batch_key = None;
    minimal.stats.reason = None;
    let minimal = serde_json::to_value(minimal).unwrap();
    let required = |s: &Value| -> BTreeSet<String> {
        s["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(required(&schema), keys(&minimal));
    assert_eq!(required(&schema["$defs"]["stats"]), keys(&minimal["stats"]));
    // And the file reads back.
    let back = MatchFile::from_json_str(&written.to_string(), Path::new("full.json")).unwrap();
    assert_eq!(back, full());
}
