//! `cargo xtask auc FILE`: pose AUC@5/10/20 (SuperGlue's `pose_auc`) from per-pair errors.

use std::path::PathBuf;

use anyhow::Context;

/// Arguments of `cargo xtask auc`.
#[derive(clap::Args, Debug)]
#[command(
    about = "Pose AUC@5/10/20 from per-pair errors",
    long_about = "Reads lines `name R_err t_err` (errors in DEGREES; `#` comments and blank lines \
                  ignored), takes max(R_err, t_err) per pair and prints `auc@5 X auc@10 Y auc@20 Z` \
                  with X, Y, Z in PERCENT (2 decimals), by SuperGlue's pose_auc (trapezoid rule). \
                  Exit code 2 on a malformed line (the message names file:line)."
)]
pub struct Args {
    /// File of `name R_err t_err` lines (degrees).
    pub file: PathBuf,
}

/// Parses the error file into per-pair max errors; `Err((line, message))` on a malformed line.
pub fn parse_errors(text: &str) -> Result<Vec<f64>, (usize, String)> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let tok: Vec<&str> = line.split_whitespace().collect();
        if tok.len() != 3 {
            return Err((
                i + 1,
                format!("expected `name R_err t_err`, found {} fields", tok.len()),
            ));
        }
        let num = |s: &str| -> Result<f64, (usize, String)> {
            let v: f64 = s
                .parse()
                .map_err(|_| (i + 1, format!("not a number: {s:?}")))?;
            if v.is_nan() || v < 0.0 {
                return Err((
                    i + 1,
                    format!("error must be a non-negative number of degrees: {s:?}"),
                ));
            }
            Ok(v)
        };
        let (r, t) = (num(tok[1])?, num(tok[2])?);
        out.push(r.max(t));
    }
    Ok(out)
}

/// Formats the three AUCs (fractions) as `auc@5 X auc@10 Y auc@20 Z` in percent.
pub fn format_auc(auc: &mesa_eval::PoseAuc) -> String {
    let [a, b, c] = auc.percent();
    format!("auc@5 {a:.2} auc@10 {b:.2} auc@20 {c:.2}")
}

/// Runs `cargo xtask auc`; returns the process exit code.
pub fn run(args: Args) -> anyhow::Result<u8> {
    let text = std::fs::read_to_string(&args.file)
        .with_context(|| format!("reading {}", args.file.display()))?;
    match parse_errors(&text) {
        Ok(errors) => {
            if errors.is_empty() {
                eprintln!("{}: no pairs", args.file.display());
                return Ok(2);
            }
            println!("{}", format_auc(&mesa_eval::PoseAuc::from_errors(&errors)));
            Ok(0)
        }
        Err((line, msg)) => {
            eprintln!("{}:{line}: {msg}", args.file.display());
            Ok(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_file() {
        // pairs: max errors 2 and 30 → points (0,0), (2, .5), (30, 1)
        // auc@5 = (2·.25 + 3·.5)/5 = 0.4; auc@10 = (0.5 + 8·.5)/10 = 0.45;
        // auc@20 = (0.5 + 18·.5)/20 = 0.475
        let text = "# header\n\na 2.0 1.0\nb 3 30 # trailing comment\n";
        let e = parse_errors(text).unwrap();
        assert_eq!(e, vec![2.0, 30.0]);
        let s = format_auc(&mesa_eval::PoseAuc::from_errors(&e));
        assert_eq!(s, "auc@5 40.00 auc@10 45.00 auc@20 47.50");
    }

    #[test]
    fn malformed_lines_name_the_line() {
        assert_eq!(parse_errors("a 1 2\nb 1\n").unwrap_err().0, 2);
        let (line, msg) = parse_errors("a 1 x\n").unwrap_err();
        assert!(line == 1 && msg.contains("not a number"), "{msg}");
        assert!(parse_errors("a 1 -2\n").is_err());
    }
}
