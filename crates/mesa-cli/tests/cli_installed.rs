//! The binary copied out of the project, as a user installs it: `mesa` and the `weights/` and
//! `models/` folders side by side in a fresh folder, run from another working directory with no
//! mesa environment variables. `mesa doctor` must find everything next to the executable (that
//! place comes before the project folder the binary was built in), and `mesa match` must run.
#![cfg(feature = "torch")]

use std::path::Path;
use std::process::Command;

mod common;
use common::{synthetic_pair, weights_present};

/// Copies `from` (a file or a folder, recursively) to `to`, hard-linking files when it can.
fn copy_tree(from: &Path, to: &Path) {
    if from.is_dir() {
        std::fs::create_dir_all(to).unwrap();
        for entry in std::fs::read_dir(from).unwrap() {
            let entry = entry.unwrap();
            copy_tree(&entry.path(), &to.join(entry.file_name()));
        }
    } else if std::fs::hard_link(from, to).is_err() {
        std::fs::copy(from, to).unwrap();
    }
}

/// `bin` with no mesa variables, an empty XDG data folder and `cwd` as working directory.
fn isolated(bin: &Path, cwd: &Path, home: &Path) -> Command {
    let mut c = Command::new(bin);
    c.current_dir(cwd)
        .env_remove("MESA_WEIGHTS_DIR")
        .env_remove("MESA_MODEL_DIR")
        .env_remove("MESA_HOME")
        .env("XDG_DATA_HOME", home)
        .env("HOME", home);
    c
}

#[test]
fn copied_binary_finds_its_files_and_matches() {
    if !weights_present() {
        return;
    }
    let root = mesa_testkit::project_root();
    let d = common::dir("cli_installed", "copied");
    let install = d.join("install");
    std::fs::create_dir_all(&install).unwrap();
    let bin = install.join("mesa");
    std::fs::copy(env!("CARGO_BIN_EXE_mesa"), &bin).unwrap();
    copy_tree(&root.join("weights"), &install.join("weights"));
    copy_tree(&root.join("models"), &install.join("models"));
    let (cwd, home) = (d.join("elsewhere"), d.join("home"));
    std::fs::create_dir_all(&cwd).unwrap();
    std::fs::create_dir_all(&home).unwrap();

    let o = isolated(&bin, &cwd, &home).arg("doctor").output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for file in [
        "xfeat.safetensors",
        "xfeat-lighterglue.safetensors",
        "aliked-n16.safetensors",
        "aliked-lightglue.safetensors",
        "similarity-v4",
    ] {
        let line = text
            .lines()
            .find(|l| l.contains(file))
            .unwrap_or_else(|| panic!("doctor names no {file}:\n{text}"));
        assert!(
            line.contains(install.to_str().unwrap()) && line.contains("next to the executable"),
            "{file} not found next to the executable:\n{text}"
        );
    }

    let [v0, v1, m0, m1] = synthetic_pair(&d);
    let out = d.join("m.json");
    let o = isolated(&bin, &cwd, &home)
        .arg("match")
        .args([&v0, &v1])
        .arg("--masks0")
        .arg(&m0)
        .arg("--masks1")
        .arg(&m1)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let file = mesa::MatchFile::load(&out).unwrap();
    assert_eq!(file.image0.size(), mesa_core::Size::new(640, 480));
}

#[test]
fn doctor_reports_the_search_order() {
    let d = common::dir("cli_installed", "doctor");
    let o = isolated(Path::new(env!("CARGO_BIN_EXE_mesa")), &d, &d)
        .arg("doctor")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    let at = |s: &str| {
        text.find(s)
            .unwrap_or_else(|| panic!("doctor does not print {s:?}:\n{text}"))
    };
    assert!(at("XDG data folder") < at("next to the executable"));
    assert!(at("next to the executable") < at("working directory"));
    assert!(text.contains("libtorch:"), "{text}");
    // Exit 0 with everything found, 1 (an installation fault, never 2) otherwise.
    let code = o.status.code();
    assert!(code == Some(0) || code == Some(1), "{code:?}");
}
