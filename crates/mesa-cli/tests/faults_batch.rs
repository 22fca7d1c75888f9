//! `mesa batch` under faults (issue #18): a panicking pair, killed-and-resumed runs, edited pairs
//! files and changed options on `--resume`, shards sharing one folder (`--merge`), and pairs
//! files with spaces, `#` in names, malformed lines and symbolic links. End to end (the binary)
//! on a synthetic pair with its exact masks; tests that match skip loudly without the XFeat
//! weights.
//!
//! `MESA_TEST_BIN=/path/to/mesa` runs these tests against another build of `mesa` (for example
//! an older one, to see them fail).
#![cfg(feature = "torch")]

use std::path::{Path, PathBuf};
use std::process::Output;

use serde_json::Value;

mod common;
use common::{mesa, weights_present};

fn dir(name: &str) -> PathBuf {
    common::dir("faults_batch", name)
}

/// Writes `view0.png`, `view1.png`, `masks0.json`, `masks1.json` into `d`.
fn synthetic_pair(d: &Path) {
    common::synthetic_pair(d);
}

/// The cheapest similarity (no learned head).
const FAST: [&str; 4] = ["--similarity", "coverage", "--features", "shared-map"];

/// A pairs-file line over the synthetic files (relative names, taken from the pairs file's
/// folder).
fn line(a: usize, b: usize) -> String {
    format!("view{a}.png view{b}.png masks{a}.json masks{b}.json")
}

fn batch(pairs: &Path, out: &Path, extra: &[&str]) -> Output {
    mesa()
        .arg("batch")
        .arg("--pairs")
        .arg(pairs)
        .arg("--out-dir")
        .arg(out)
        .args(FAST)
        .args(extra)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(path: &Path) -> Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

fn pair_file(out: &Path, line: usize) -> PathBuf {
    out.join(format!("pair_{line:05}.json"))
}

fn file_name(v: &Value) -> String {
    Path::new(v["path"].as_str().unwrap())
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned()
}

fn failed_lines(summary: &Value) -> Vec<u64> {
    summary["failed"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["line"].as_u64().unwrap())
        .collect()
}

/// A pair that panics in its worker is reported as failed (with the panic message) and the
/// batch goes on with a fresh pipeline; the summary is written and the exit code is 1 (a panic is
/// an internal error). Forced with the debug-build-only `MESA_BATCH_TEST_PANIC`.
#[test]
fn panicking_pair_is_reported_and_the_batch_goes_on() {
    if !cfg!(debug_assertions) {
        mesa_testkit::skip(
            "panicking-pair check",
            "MESA_BATCH_TEST_PANIC is honoured by debug builds only",
        );
        return;
    }
    if !weights_present() {
        return;
    }
    let d = dir("panic");
    synthetic_pair(&d);
    std::fs::copy(d.join("view0.png"), d.join("panic_here.png")).unwrap();
    let pairs = d.join("pairs.txt");
    std::fs::write(
        &pairs,
        format!(
            "{}\npanic_here.png view1.png masks0.json masks1.json\n{}\n",
            line(0, 1),
            line(1, 0)
        ),
    )
    .unwrap();
    let out = d.join("out");
    let o = mesa()
        .env("MESA_BATCH_TEST_PANIC", "panic_here")
        .arg("batch")
        .arg("--pairs")
        .arg(&pairs)
        .arg("--out-dir")
        .arg(&out)
        .args(FAST)
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("line 2 FAILED") && err.contains("panicked"),
        "{err}"
    );
    let s = json(&out.join("batch_summary.json"));
    assert_eq!(s["done"], serde_json::json!([1, 3]), "{s}");
    assert_eq!(failed_lines(&s), vec![2]);
    let f = &s["failed"][0];
    assert!(
        f["error"].as_str().unwrap().contains("injected panic"),
        "{f}"
    );
    assert_eq!(f["internal"], true);
    assert!(pair_file(&out, 1).is_file() && pair_file(&out, 3).is_file());
    assert!(!pair_file(&out, 2).exists());
}

/// A killed batch (outputs missing, truncated, empty; a stale temporary file) resumed with
/// `--resume` ends with the same matches as a clean run, keeps only the intact outputs and
/// leaves no temporary file.
#[test]
fn killed_and_resumed_batch_equals_a_clean_one() {
    if !weights_present() {
        return;
    }
    let d = dir("resume");
    synthetic_pair(&d);
    let pairs = d.join("pairs.txt");
    std::fs::write(
        &pairs,
        format!(
            "{}\n{}\n{}\n{}\n",
            line(0, 1),
            line(1, 0),
            line(0, 0),
            line(1, 1)
        ),
    )
    .unwrap();
    let clean = d.join("clean");
    let o = batch(&pairs, &clean, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));

    let killed = d.join("killed");
    std::fs::create_dir_all(&killed).unwrap();
    for l in 1..=4 {
        std::fs::copy(pair_file(&clean, l), pair_file(&killed, l)).unwrap();
    }
    let text = std::fs::read_to_string(pair_file(&killed, 1)).unwrap();
    std::fs::write(pair_file(&killed, 1), &text[..text.len() / 2]).unwrap();
    std::fs::write(pair_file(&killed, 2), "").unwrap();
    std::fs::remove_file(pair_file(&killed, 3)).unwrap();
    let stale = killed.join("pair_00003.json.tmp");
    std::fs::write(&stale, &text[..10]).unwrap();

    let o = batch(&pairs, &killed, &["--resume"]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("is not a complete match file"), "{err}");
    assert!(err.contains("is empty"), "{err}");
    let s = json(&killed.join("batch_summary.json"));
    assert_eq!(s["done"], serde_json::json!([1, 2, 3]), "{s}");
    assert_eq!(s["skipped"], serde_json::json!([4]), "{s}");
    assert!(!stale.exists(), "stale temporary file left");
    for l in 1..=4 {
        let (a, b) = (json(&pair_file(&clean, l)), json(&pair_file(&killed, l)));
        assert_eq!(a["matches"], b["matches"], "line {l}");
        assert_eq!(a["batch_key"], b["batch_key"], "line {l}");
        assert!(a["batch_key"].is_string(), "line {l}: no batch_key");
    }
    let leftovers: Vec<_> = std::fs::read_dir(&killed)
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

/// `--resume` checks each output's key, not its line number: after a comment is inserted above
/// the pairs, every output holds its own pair; after `--similarity` changes, every pair is
/// matched again; with unchanged inputs and options, nothing is.
#[test]
fn resume_follows_pairs_and_options_not_line_numbers() {
    if !weights_present() {
        return;
    }
    let d = dir("rekey");
    synthetic_pair(&d);
    let pairs = d.join("pairs.txt");
    let out = d.join("out");
    std::fs::write(&pairs, format!("{}\n{}\n", line(0, 1), line(1, 0))).unwrap();
    let o = batch(&pairs, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));

    std::fs::write(
        &pairs,
        format!("# a comment added later\n{}\n{}\n", line(0, 1), line(1, 0)),
    )
    .unwrap();
    let o = batch(&pairs, &out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for (l, first, second) in [(2, "view0.png", "view1.png"), (3, "view1.png", "view0.png")] {
        let v = json(&pair_file(&out, l));
        assert_eq!(file_name(&v["image0"]), first, "line {l}");
        assert_eq!(file_name(&v["image1"]), second, "line {l}");
    }
    let s = json(&out.join("batch_summary.json"));
    assert_eq!(s["done"], serde_json::json!([2, 3]), "{s}");

    // Another similarity: nothing finished is reused.
    let o = mesa()
        .arg("batch")
        .arg("--pairs")
        .arg(&pairs)
        .arg("--out-dir")
        .arg(&out)
        .args(["--similarity", "descriptor", "--features", "shared-map"])
        .arg("--resume")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s = json(&out.join("batch_summary.json"));
    assert_eq!(s["done"], serde_json::json!([2, 3]), "{s}");
    assert_eq!(s["skipped"], serde_json::json!([]), "{s}");
    assert_eq!(json(&pair_file(&out, 2))["similarity"], "descriptor");

    // Same inputs and options: everything is kept.
    let o = mesa()
        .arg("batch")
        .arg("--pairs")
        .arg(&pairs)
        .arg("--out-dir")
        .arg(&out)
        .args(["--similarity", "descriptor", "--features", "shared-map"])
        .arg("--resume")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let s = json(&out.join("batch_summary.json"));
    assert_eq!(s["skipped"], serde_json::json!([2, 3]), "{s}");
    assert_eq!(s["done"], serde_json::json!([]), "{s}");
}

/// Two `--shard i/2` runs writing into one folder at the same time keep separate summaries;
/// `--merge` joins them into the `batch_summary.json` a one-shot run writes, and refuses while a
/// shard's summary is missing.
#[test]
fn shards_sharing_a_folder_merge_to_the_one_shot_summary() {
    if !weights_present() {
        return;
    }
    let d = dir("shards");
    synthetic_pair(&d);
    let pairs = d.join("pairs.txt");
    std::fs::write(
        &pairs,
        format!(
            "{}\nmalformed_line.png\n{}\n{}\n",
            line(0, 1),
            line(1, 0),
            line(0, 0)
        ),
    )
    .unwrap();
    let one = d.join("one");
    let o = batch(&pairs, &one, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));

    let shared = d.join("shared");
    let spawn = |shard: &str| {
        mesa()
            .arg("batch")
            .arg("--pairs")
            .arg(&pairs)
            .arg("--out-dir")
            .arg(&shared)
            .args(FAST)
            .args(["--shard", shard])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn("0/2"), spawn("1/2"));
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    // Shard 0 holds lines 1 and 3, shard 1 the malformed line 2 and line 4.
    assert_eq!(a.status.code(), Some(0), "{}", stderr(&a));
    assert_eq!(b.status.code(), Some(2), "{}", stderr(&b));
    assert!(shared.join("batch_summary.shard-0-of-2.json").is_file());
    assert!(shared.join("batch_summary.shard-1-of-2.json").is_file());
    assert!(
        !shared.join("batch_summary.json").exists(),
        "a shard wrote the whole batch's summary"
    );

    let o = mesa()
        .arg("batch")
        .arg("--merge")
        .arg(&shared)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let (merged, oneshot) = (
        json(&shared.join("batch_summary.json")),
        json(&one.join("batch_summary.json")),
    );
    assert_eq!(merged, oneshot);
    assert_eq!(oneshot["done"], serde_json::json!([1, 3, 4]));
    assert_eq!(failed_lines(&oneshot), vec![2]);
    for l in [1, 3, 4] {
        let (x, y) = (json(&pair_file(&one, l)), json(&pair_file(&shared, l)));
        assert_eq!(x["matches"], y["matches"], "line {l}");
    }

    std::fs::remove_file(shared.join("batch_summary.shard-1-of-2.json")).unwrap();
    let o = mesa()
        .arg("batch")
        .arg("--merge")
        .arg(&shared)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("missing batch_summary.shard-1-of-2.json"),
        "{}",
        stderr(&o)
    );
}

/// `--merge` on a folder without shard summaries is the user's error (exit 2, naming the folder).
#[test]
fn merge_without_shard_summaries_is_exit_2() {
    let d = dir("merge_empty");
    let o = mesa().arg("batch").arg("--merge").arg(&d).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("no shard summaries") && err.contains("merge_empty"),
        "{err}"
    );
}

/// Paths with spaces in double quotes, and a `#` inside a path (not a comment).
#[test]
fn pairs_file_quotes_spaces_and_keeps_hash_in_paths() {
    if !weights_present() {
        return;
    }
    let d = dir("quoting");
    synthetic_pair(&d);
    let spaced = d.join("my data");
    std::fs::create_dir_all(&spaced).unwrap();
    for (from, to) in [
        ("view0.png", "my data/view 0.png"),
        ("masks0.json", "my data/masks 0.json"),
        ("view1.png", "v#1.png"),
        ("masks1.json", "m#1.json"),
    ] {
        std::fs::copy(d.join(from), d.join(to)).unwrap();
    }
    let pairs = d.join("pairs.txt");
    std::fs::write(
        &pairs,
        "# spaces, quoted\n\"my data/view 0.png\" \"my data/view 0.png\" \"my data/masks 0.json\" \
         \"my data/masks 0.json\"\n\
         v#1.png v#1.png m#1.json m#1.json # a `#` after a space starts a comment\n",
    )
    .unwrap();
    let out = d.join("out");
    let o = batch(&pairs, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        json(&out.join("batch_summary.json"))["done"],
        serde_json::json!([2, 3])
    );
    assert_eq!(
        file_name(&json(&pair_file(&out, 2))["image0"]),
        "view 0.png"
    );
    assert_eq!(file_name(&json(&pair_file(&out, 3))["image1"]), "v#1.png");
}

/// A malformed line is a failed line of the summary (file and line named); the other lines run.
#[test]
fn malformed_line_fails_alone() {
    if !weights_present() {
        return;
    }
    let d = dir("malformed");
    synthetic_pair(&d);
    let pairs = d.join("pairs.txt");
    std::fs::write(
        &pairs,
        format!(
            "{}\nonly_one_field.png\n\"unterminated view1.png\n{}\n",
            line(0, 1),
            line(1, 0)
        ),
    )
    .unwrap();
    let out = d.join("out");
    let o = batch(&pairs, &out, &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("pairs.txt:2: expected"), "{err}");
    assert!(
        err.contains("pairs.txt:3: field 1: unterminated quote"),
        "{err}"
    );
    let s = json(&out.join("batch_summary.json"));
    assert_eq!(s["done"], serde_json::json!([1, 4]), "{s}");
    assert_eq!(failed_lines(&s), vec![2, 3]);
    assert_eq!(s["failed"][0]["text"], "only_one_field.png");
    assert!(pair_file(&out, 1).is_file() && pair_file(&out, 4).is_file());
}

/// Relative paths are taken from the pairs file's real folder, also when it is reached through
/// a symbolic link from elsewhere (and `mesa` runs in yet another folder).
#[cfg(unix)]
#[test]
fn relative_paths_follow_the_real_pairs_file() {
    if !weights_present() {
        return;
    }
    let d = dir("symlink");
    let data = d.join("data");
    let elsewhere = d.join("elsewhere");
    std::fs::create_dir_all(&data).unwrap();
    std::fs::create_dir_all(&elsewhere).unwrap();
    synthetic_pair(&data);
    std::fs::write(data.join("pairs.txt"), format!("{}\n", line(0, 1))).unwrap();
    std::os::unix::fs::symlink(data.join("pairs.txt"), elsewhere.join("link.txt")).unwrap();
    let o = mesa()
        .current_dir(&elsewhere)
        .arg("batch")
        .args(["--pairs", "link.txt", "--out-dir", "out"])
        .args(FAST)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&pair_file(&elsewhere.join("out"), 1));
    assert_eq!(
        Path::new(v["image0"]["path"].as_str().unwrap()),
        std::fs::canonicalize(data.join("view0.png")).unwrap()
    );
}

/// A pipeline that cannot be set up (here a `--config` that is not JSON) fails every pair with
/// that error, still writes the summary, and exits 2 naming the file (the user's input).
#[test]
fn bad_config_fails_every_pair_and_still_writes_the_summary() {
    let d = dir("bad_config");
    synthetic_pair(&d);
    let pairs = d.join("pairs.txt");
    std::fs::write(&pairs, format!("{}\n{}\n", line(0, 1), line(1, 0))).unwrap();
    std::fs::write(d.join("bad.json"), "{not json").unwrap();
    let out = d.join("out");
    let o = mesa()
        .current_dir(&d)
        .arg("batch")
        .arg("--pairs")
        .arg(&pairs)
        .arg("--out-dir")
        .arg(&out)
        .args(["--config", "bad.json"])
        .args(FAST)
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("bad.json"), "{err}");
    let s = json(&out.join("batch_summary.json"));
    assert_eq!(failed_lines(&s), vec![1, 2], "{s}");
    for f in s["failed"].as_array().unwrap() {
        assert!(f["error"].as_str().unwrap().contains("bad.json"), "{f}");
        assert!(f.get("internal").is_none(), "{f}");
    }
}
