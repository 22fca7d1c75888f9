//! Test support shared by the workspace's integration tests and benches: the project root, and
//! the assets a test needs that the repository does not hold — converted model weights
//! (`weights/*.safetensors`, `models/…`, made by `cargo xtask setup`), real data sets under
//! `$MESA_DATA_DIR`, and Python oracles in the project venv.
//!
//! A test asks for an asset and gets its path back when it is present:
//!
//! ```no_run
//! let Some(weights) = mesa_testkit::require_weights("weights/xfeat.safetensors", "XFeat weights")
//! else {
//!     return;
//! };
//! ```
//!
//! When the asset is missing:
//!
//! - by default the test is *skipped loudly*: a `SKIPPED:` line on stderr, one line appended to
//!   [`skip_log_path`] (`target/mesa-skips.log`), and the call returns `None`;
//! - with `MESA_REQUIRE_ASSETS=1` ([`REQUIRE_ASSETS_ENV`]) the call panics, naming the asset and
//!   how to get it, so the test fails. `cargo xtask test` sets it, since its setup step has just
//!   installed everything.
//!
//! Real data is the exception: with `$MESA_DATA_DIR` unset, data tests are skipped loudly even
//! under the switch (the project's rule); with it set, a missing set fails under the switch.
//!
//! See `docs/testing.md`.

use std::ffi::OsStr;
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Environment variable that turns a missing asset into a test failure (`1`; any value but
/// empty, `0` or `false` counts as on).
pub const REQUIRE_ASSETS_ENV: &str = "MESA_REQUIRE_ASSETS";

/// Environment variable naming the folder that holds the real data sets.
pub const DATA_DIR_ENV: &str = "MESA_DATA_DIR";

/// Environment variable naming a Python to use instead of the project venv's.
pub const PYTHON_ENV: &str = "MESA_PYTHON";

/// How to get what `cargo xtask setup` installs.
pub const SETUP_HINT: &str = "run `cargo xtask setup`";

/// File name of the skip log inside the target folder.
pub const SKIP_LOG_FILE: &str = "mesa-skips.log";

/// The repository root: the compile-time `MESA_PROJECT_ROOT` (set by `.cargo/config.toml`),
/// else two folders above this crate's manifest.
pub fn project_root() -> PathBuf {
    match option_env!("MESA_PROJECT_ROOT") {
        Some(r) if !r.is_empty() => PathBuf::from(r),
        _ => {
            let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
            manifest
                .ancestors()
                .nth(2)
                .map_or_else(|| manifest.join("../.."), Path::to_path_buf)
        }
    }
}

/// Cargo's target folder: `$CARGO_TARGET_DIR` (relative to the project root when relative),
/// else `<project root>/target`.
pub fn target_dir() -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(d) if !d.is_empty() => project_root().join(d),
        _ => project_root().join("target"),
    }
}

/// The skip log: `<target folder>/mesa-skips.log`, one line per loud skip.
pub fn skip_log_path() -> PathBuf {
    target_dir().join(SKIP_LOG_FILE)
}

/// Whether `MESA_REQUIRE_ASSETS` is on in this process.
pub fn assets_required() -> bool {
    switch_is_on(std::env::var_os(REQUIRE_ASSETS_ENV).as_deref())
}

/// Skips loudly for a reason that is not a missing asset (a debug-only hook in a release build,
/// a permission check as root): stderr and the skip log, never a failure. The caller returns.
pub fn skip(what: &str, why: &str) {
    skip_with(what, why, Some(&skip_log_path()));
}

/// `found` when it is `Some`; otherwise the asset `what` is missing for reason `why` (which
/// should say how to get it): a panic under `MESA_REQUIRE_ASSETS`, else a loud skip and `None`.
#[track_caller]
pub fn require<T>(found: Option<T>, what: &str, why: &str) -> Option<T> {
    require_with(found, what, why, &Policy::from_env())
}

/// The file or folder `path` (relative paths are taken from the project root) when it exists;
/// otherwise the asset `what` is missing ([`require`]) and `how_to_get` says how to get it.
#[track_caller]
pub fn require_file(path: impl AsRef<Path>, what: &str, how_to_get: &str) -> Option<PathBuf> {
    require_file_with(path.as_ref(), what, how_to_get, &Policy::from_env())
}

/// [`require_file`] for something `cargo xtask setup` installs (weights, model folders).
#[track_caller]
pub fn require_weights(path: impl AsRef<Path>, what: &str) -> Option<PathBuf> {
    require_file(path, what, SETUP_HINT)
}

/// `$MESA_DATA_DIR` when it is set (and not empty); otherwise a loud skip and `None`, also under
/// `MESA_REQUIRE_ASSETS` (tests on real data are skipped when no data is given).
pub fn require_data_dir() -> Option<PathBuf> {
    data_dir_with(
        std::env::var_os(DATA_DIR_ENV).as_deref(),
        "real data",
        &log(),
    )
}

/// The data set `$MESA_DATA_DIR/<set>`: a loud skip when `$MESA_DATA_DIR` is unset (also under
/// `MESA_REQUIRE_ASSETS`); when it is set but lacks the set, the set is missing ([`require`]).
#[track_caller]
pub fn require_data(set: &str) -> Option<PathBuf> {
    require_data_with(
        std::env::var_os(DATA_DIR_ENV).as_deref(),
        set,
        &Policy::from_env(),
    )
}

/// The Python the tests run oracles with: `$MESA_PYTHON`, else the project venv's
/// `.venv/bin/python`.
pub fn python() -> PathBuf {
    match std::env::var_os(PYTHON_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => project_root().join(".venv/bin/python"),
    }
}

/// [`python`] when it can import every module of `modules` (dotted names allowed); otherwise
/// those modules are missing ([`require`]).
#[track_caller]
pub fn require_python_modules(modules: &[&str]) -> Option<PathBuf> {
    require_python_with(&python(), modules, &Policy::from_env())
}

/// What to do about a missing asset: fail, or skip and log where.
#[derive(Debug, Clone)]
struct Policy {
    /// Fail (panic) instead of skipping.
    required: bool,
    /// The skip log, if skips are logged.
    log: Option<PathBuf>,
}

impl Policy {
    /// The policy of this process: the switch from the environment, the project's skip log.
    fn from_env() -> Self {
        Self {
            required: assets_required(),
            log: log(),
        }
    }
}

/// The skip log of this process.
fn log() -> Option<PathBuf> {
    Some(skip_log_path())
}

/// Whether a value of the switch variable turns it on.
fn switch_is_on(value: Option<&OsStr>) -> bool {
    match value.map(|v| v.to_string_lossy().trim().to_ascii_lowercase()) {
        Some(v) => !v.is_empty() && v != "0" && v != "false",
        None => false,
    }
}

#[track_caller]
fn require_with<T>(found: Option<T>, what: &str, why: &str, policy: &Policy) -> Option<T> {
    if found.is_some() {
        return found;
    }
    if policy.required {
        panic!(
            "{what} missing: {why} ({REQUIRE_ASSETS_ENV} is on: a missing asset fails the test; \
             unset it to skip instead)"
        );
    }
    skip_with(&format!("{what} missing"), why, policy.log.as_deref());
    None
}

#[track_caller]
fn require_file_with(
    path: &Path,
    what: &str,
    how_to_get: &str,
    policy: &Policy,
) -> Option<PathBuf> {
    let path = project_root().join(path);
    let found = path.exists().then(|| path.clone());
    require_with(
        found,
        what,
        &format!("{} not found; {how_to_get}", path.display()),
        policy,
    )
}

/// The data folder of `value` (`$MESA_DATA_DIR`), or a loud skip (never a failure) naming
/// `what` the test wanted.
fn data_dir_with(value: Option<&OsStr>, what: &str, log: &Option<PathBuf>) -> Option<PathBuf> {
    match value {
        Some(d) if !d.is_empty() => Some(PathBuf::from(d)),
        _ => {
            skip_with(
                &format!("{what} missing"),
                &format!("{DATA_DIR_ENV} unset (tests on real data are skipped without it)"),
                log.as_deref(),
            );
            None
        }
    }
}

#[track_caller]
fn require_data_with(value: Option<&OsStr>, set: &str, policy: &Policy) -> Option<PathBuf> {
    let what = format!("data set `{set}`");
    let dir = data_dir_with(value, &what, &policy.log)?;
    require_file_with(
        &dir.join(set),
        &what,
        &format!("put the `{set}` set under ${DATA_DIR_ENV}"),
        policy,
    )
}

#[track_caller]
fn require_python_with(python: &Path, modules: &[&str], policy: &Policy) -> Option<PathBuf> {
    let why = match Command::new(python)
        .arg("-c")
        .arg(format!("import {}", modules.join(", ")))
        .output()
    {
        Ok(o) if o.status.success() => return Some(python.to_path_buf()),
        Ok(o) => {
            let stderr = String::from_utf8_lossy(&o.stderr);
            let last = stderr.lines().rev().find(|l| !l.trim().is_empty());
            format!(
                "{} cannot import them ({}); {SETUP_HINT}",
                python.display(),
                last.unwrap_or("no message").trim()
            )
        }
        Err(e) => format!("{} cannot be run ({e}); {SETUP_HINT}", python.display()),
    };
    require_with(
        None,
        &format!("Python modules {}", modules.join(", ")),
        &why,
        policy,
    )
}

/// Says a skip on stderr and appends it to `log` (write errors ignored).
fn skip_with(what: &str, why: &str, log: Option<&Path>) {
    eprintln!("SKIPPED: {what}: {why}");
    if let Some(log) = log {
        append_line(log, &skip_line(&caller(), what, why));
    }
}

/// One line of the skip log.
fn skip_line(caller: &str, what: &str, why: &str) -> String {
    format!("{caller}: {what}: {why}")
}

/// Appends `line` to `log` in one write (lines of parallel tests do not interleave).
fn append_line(log: &Path, line: &str) {
    if let Some(dir) = log.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    if let Ok(mut file) = OpenOptions::new().create(true).append(true).open(log) {
        let _ = file.write_all(format!("{line}\n").as_bytes());
    }
}

/// Who skipped: `<package>/<test binary>::<test>` as far as known (cargo sets the package in
/// the environment of the tests it runs; libtest names each test's thread after the test).
fn caller() -> String {
    let binary = std::env::current_exe()
        .ok()
        .and_then(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .map(|stem| without_hash(&stem).to_string())
        .unwrap_or_else(|| "?".to_string());
    let mut who = match std::env::var("CARGO_PKG_NAME") {
        Ok(package) if !package.is_empty() => format!("{package}/{binary}"),
        _ => binary,
    };
    if let Some(test) = std::thread::current().name().filter(|n| *n != "main") {
        who.push_str("::");
        who.push_str(test);
    }
    who
}

/// A test binary's name without cargo's `-<16 hex digits>` suffix.
fn without_hash(stem: &str) -> &str {
    match stem.rsplit_once('-') {
        Some((name, hash)) if hash.len() == 16 && hash.chars().all(|c| c.is_ascii_hexdigit()) => {
            name
        }
        _ => stem,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_log(name: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!(
            "mesa-testkit-{}-{name}/{SKIP_LOG_FILE}",
            std::process::id()
        ));
        let _ = std::fs::remove_file(&p);
        p
    }

    fn policy(required: bool, log: Option<PathBuf>) -> Policy {
        Policy { required, log }
    }

    fn panic_message(e: Box<dyn std::any::Any + Send>) -> String {
        match e.downcast::<String>() {
            Ok(s) => *s,
            Err(e) => e
                .downcast::<&str>()
                .map(|s| s.to_string())
                .unwrap_or_default(),
        }
    }

    const ABSENT: &str = "/nonexistent/mesa-testkit/weights.safetensors";

    #[test]
    fn a_present_file_is_returned_with_the_switch_on_or_off() {
        let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
        for required in [false, true] {
            let got = require_file_with(&manifest, "manifest", "-", &policy(required, None));
            assert_eq!(got.as_deref(), Some(manifest.as_path()));
        }
    }

    #[test]
    fn a_relative_path_is_taken_from_the_project_root() {
        let got = require_file_with(
            Path::new("crates/mesa-testkit/Cargo.toml"),
            "manifest",
            "-",
            &policy(true, None),
        );
        assert_eq!(
            got,
            Some(project_root().join("crates/mesa-testkit/Cargo.toml"))
        );
    }

    #[test]
    fn a_missing_file_is_skipped_and_logged_with_the_switch_off() {
        let log = temp_log("skip");
        let got = require_file_with(
            Path::new(ABSENT),
            "XFeat weights",
            SETUP_HINT,
            &policy(false, Some(log.clone())),
        );
        assert_eq!(got, None);
        let text = std::fs::read_to_string(&log).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1, "{text}");
        assert!(
            lines[0].contains(&format!(
                "XFeat weights missing: {ABSENT} not found; run `cargo xtask setup`"
            )),
            "{text}"
        );
        assert!(
            lines[0].contains("a_missing_file_is_skipped_and_logged_with_the_switch_off"),
            "the line names the test: {text}"
        );
    }

    #[test]
    #[should_panic(expected = "XFeat weights missing: /nonexistent/mesa-testkit/weights")]
    fn a_missing_file_panics_with_the_switch_on() {
        require_file_with(
            Path::new(ABSENT),
            "XFeat weights",
            SETUP_HINT,
            &policy(true, None),
        );
    }

    #[test]
    fn the_panic_names_the_asset_how_to_get_it_and_the_switch() {
        let e = std::panic::catch_unwind(|| {
            require_with(
                None::<()>,
                "MobileSAM weights",
                "run `cargo xtask setup`",
                &policy(true, None),
            )
        })
        .unwrap_err();
        let msg = panic_message(e);
        for needle in ["MobileSAM weights", "cargo xtask setup", REQUIRE_ASSETS_ENV] {
            assert!(msg.contains(needle), "{needle} not in {msg}");
        }
    }

    #[test]
    fn data_sets_skip_without_the_data_folder_even_with_the_switch_on() {
        let log = temp_log("data-unset");
        for value in [None, Some(OsStr::new(""))] {
            let got = require_data_with(value, "oxford-boat", &policy(true, Some(log.clone())));
            assert_eq!(got, None);
        }
        let text = std::fs::read_to_string(&log).unwrap();
        assert_eq!(text.lines().count(), 2, "{text}");
        assert!(
            text.lines()
                .all(|l| l.contains("data set `oxford-boat` missing: MESA_DATA_DIR unset")),
            "{text}"
        );
    }

    #[test]
    fn a_missing_data_set_panics_with_the_switch_on_and_skips_with_it_off() {
        let data = Path::new(env!("CARGO_MANIFEST_DIR"));
        let e = std::panic::catch_unwind(|| {
            require_data_with(Some(data.as_os_str()), "no-such-set", &policy(true, None))
        })
        .unwrap_err();
        let msg = panic_message(e);
        assert!(
            msg.contains("data set `no-such-set` missing") && msg.contains("MESA_DATA_DIR"),
            "{msg}"
        );
        let got = require_data_with(Some(data.as_os_str()), "no-such-set", &policy(false, None));
        assert_eq!(got, None);
    }

    #[test]
    fn a_present_data_set_is_returned() {
        let data = Path::new(env!("CARGO_MANIFEST_DIR"));
        let got = require_data_with(Some(data.as_os_str()), "src", &policy(true, None));
        assert_eq!(got, Some(data.join("src")));
    }

    #[test]
    fn a_python_that_cannot_run_panics_with_the_switch_on_and_skips_with_it_off() {
        let absent = Path::new("/nonexistent/mesa-testkit/python");
        let e = std::panic::catch_unwind(|| {
            require_python_with(absent, &["numpy", "cv2"], &policy(true, None))
        })
        .unwrap_err();
        let msg = panic_message(e);
        assert!(
            msg.contains("Python modules numpy, cv2 missing")
                && msg.contains("/nonexistent/mesa-testkit/python"),
            "{msg}"
        );
        assert_eq!(
            require_python_with(absent, &["numpy"], &policy(false, None)),
            None
        );
    }

    #[test]
    fn the_switch_reads_one_as_on_and_empty_zero_false_as_off() {
        for (value, on) in [
            (None, false),
            (Some(""), false),
            (Some("0"), false),
            (Some("false"), false),
            (Some("1"), true),
            (Some("yes"), true),
        ] {
            assert_eq!(switch_is_on(value.map(OsStr::new)), on, "{value:?}");
        }
    }

    #[test]
    fn test_binary_names_lose_cargos_hash() {
        assert_eq!(without_hash("parity_live-0123456789abcdef"), "parity_live");
        assert_eq!(without_hash("cli-match"), "cli-match");
        assert_eq!(without_hash("mesa_testkit"), "mesa_testkit");
    }

    #[test]
    fn the_project_root_is_the_workspace() {
        let root = project_root();
        assert!(
            root.join("crates/mesa-testkit/Cargo.toml").is_file(),
            "{}",
            root.display()
        );
        assert_eq!(skip_log_path().file_name(), Some(OsStr::new(SKIP_LOG_FILE)));
    }
}
