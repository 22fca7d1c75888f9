//! Log lines on a stderr that is not a terminal (a pipe, a CI log, a file) carry no ANSI colour
//! codes, at `-v` and at `-vv` (span timings); the logs themselves are still written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-logs-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `mesa <verbosity> segment --segmenter builtin` on a drawn image, stderr captured to a pipe,
/// with neither `RUST_LOG` nor `NO_COLOR` set (so only the pipe turns colour off).
fn segment_logs(d: &Path, verbosity: &str) -> Output {
    let img = d.join("img.png");
    let mut buf = image::RgbImage::from_pixel(160, 120, image::Rgb([120, 120, 120]));
    for y in 20..80 {
        for x in 15..100 {
            buf.put_pixel(x, y, image::Rgb([220, 40, 40]));
        }
    }
    buf.save(&img).unwrap();
    Command::new(env!("CARGO_BIN_EXE_mesa"))
        .env_remove("RUST_LOG")
        .env_remove("NO_COLOR")
        .arg(verbosity)
        .args(["segment", "--segmenter", "builtin"])
        .arg(&img)
        .arg("--out")
        .arg(d.join("masks.json"))
        .output()
        .expect("running mesa")
}

#[test]
fn logs_into_a_pipe_have_no_colour_codes() {
    for (name, verbosity) in [("info", "-v"), ("debug", "-vv")] {
        let d = tmp(name);
        let o = segment_logs(&d, verbosity);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{verbosity}: {err}");
        assert!(err.contains("segments"), "{verbosity}: no log line: {err}");
        assert!(
            !err.contains("\x1b["),
            "{verbosity}: ANSI escape codes in piped logs: {err:?}"
        );
    }
}
