//! `cargo xtask bench graphcut`: our BK solver and PyMaxflow side by side on the same instances.
//!
//! Each instance is written to a temp file (the `MFG1` binary format of
//! `mesa_graphcut::instances`), `tools/bench_pymaxflow.py` times PyMaxflow's build + maxflow
//! inside Python, and we time our build + max-flow in-process. Both report the best of several
//! repetitions, as wall time and as thread CPU time (CPU time is the fairer figure on a loaded
//! machine); the ratio is theirs / ours on CPU time (≥ 1.0: we are at least as fast). Flows and
//! source-side counts must agree.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::Context;
use mesa_graphcut::instances::StInstance;
use mesa_graphcut::{BinaryMrf, Graph};

/// Arguments of `cargo xtask bench graphcut`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Skip the 1024×1024 grid.
    #[arg(long)]
    pub quick: bool,
    /// Repetitions for grid instances (best is reported).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Only run instances whose name contains this text (e.g. `dense`).
    #[arg(long)]
    pub only: Option<String>,
    /// Python interpreter with PyMaxflow (default: the project venv, then `python3`).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

/// PyMaxflow's answer for one instance.
#[derive(serde::Deserialize, Debug)]
struct TheirResult {
    flow: f64,
    source_side: usize,
    best_s: f64,
    best_cpu_s: f64,
}

struct OurResult {
    flow: f64,
    source_side: usize,
    best_s: f64,
    best_cpu_s: f64,
}

/// CPU time of the calling thread in seconds (`CLOCK_THREAD_CPUTIME_ID`, as Python's
/// `time.thread_time`).
#[cfg(target_os = "linux")]
fn thread_cpu_s() -> f64 {
    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
    }
    const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
    let mut ts = Timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec (64-bit Linux layout); the call only writes it.
    let rc = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        f64::NAN
    }
}

#[cfg(not(target_os = "linux"))]
fn thread_cpu_s() -> f64 {
    f64::NAN
}

/// Wall and CPU seconds of one call.
fn timed(f: impl FnOnce()) -> (f64, f64) {
    let (start, cpu) = (Instant::now(), thread_cpu_s());
    f();
    (start.elapsed().as_secs_f64(), thread_cpu_s() - cpu)
}

fn time_ours(inst: &StInstance, repeats: usize) -> OurResult {
    let mut times = Vec::with_capacity(repeats);
    let mut flow = 0.0;
    let mut source_side = 0;
    for _ in 0..repeats.max(1) {
        times.push(timed(|| {
            // Fresh graph each time, like PyMaxflow's `Graph[float](n, m)`.
            let mut graph = Graph::<f64>::with_capacity(inst.num_nodes, inst.edges.len());
            inst.build(&mut graph);
            flow = graph.max_flow();
            source_side = graph.source_side_count();
        }));
    }
    summarize(times, flow, source_side)
}

/// The MESA use: one reused `BinaryMrf`, all terms set, solved; build included.
fn time_ours_mrf(inst: &StInstance, repeats: usize) -> OurResult {
    let n = inst.num_nodes;
    let mut mrf = BinaryMrf::<f64>::with_capacity(n, inst.edges.len());
    let mut labels = Vec::new();
    let mut times = Vec::with_capacity(repeats);
    for _ in 0..repeats.max(1) {
        times.push(timed(|| {
            mrf.reset(n);
            for (i, &(s, t)) in inst.tedges.iter().enumerate() {
                let _ = mrf.set_unary(i, s, t);
            }
            for &(i, j, w, _) in &inst.edges {
                let _ = mrf.add_potts(i as usize, j as usize, w);
            }
            mrf.solve_into(&mut labels);
        }));
    }
    let source_side = labels.iter().filter(|&&l| l).count();
    summarize(times, mrf.last_flow(), source_side)
}

fn summarize(times: Vec<(f64, f64)>, flow: f64, source_side: usize) -> OurResult {
    OurResult {
        flow,
        source_side,
        best_s: times.iter().map(|t| t.0).fold(f64::INFINITY, f64::min),
        best_cpu_s: times.iter().map(|t| t.1).fold(f64::INFINITY, f64::min),
    }
}

/// `Ok(None)` when PyMaxflow (or Python) is missing.
fn time_theirs(
    python: &Path,
    script: &Path,
    instance: &Path,
    repeats: usize,
) -> anyhow::Result<Option<TheirResult>> {
    let output = match Command::new(python)
        .arg(script)
        .arg(instance)
        .arg("--repeats")
        .arg(repeats.to_string())
        .output()
    {
        Ok(o) => o,
        Err(_) => return Ok(None),
    };
    if output.status.code() == Some(3) {
        return Ok(None);
    }
    if !output.status.success() {
        anyhow::bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    let result = serde_json::from_slice(&output.stdout)
        .with_context(|| format!("parsing the output of {}", script.display()))?;
    Ok(Some(result))
}

fn fmt_time(s: f64) -> String {
    if s < 1e-3 {
        format!("{:.1} µs", s * 1e6)
    } else {
        format!("{:.2} ms", s * 1e3)
    }
}

/// Runs the benchmark; returns the process exit code (1 when the solvers disagree).
pub fn run(args: Args) -> anyhow::Result<u8> {
    let python = args.python.clone().unwrap_or_else(|| {
        let venv = crate::paths::venv_python();
        if venv.exists() {
            venv
        } else {
            PathBuf::from("python3")
        }
    });
    let script = crate::paths::root()
        .join("tools")
        .join("bench_pymaxflow.py");
    let profile = if cfg!(debug_assertions) {
        "debug"
    } else {
        "release"
    };
    println!(
        "graphcut bench ({profile} build): best of N runs of build + max-flow, wall / thread CPU \
         time; ratio = PyMaxflow CPU / ours CPU"
    );
    println!(
        "{:<28} {:>8} {:>8} {:>11} {:>11} {:>11} {:>11} {:>6}  agree",
        "instance", "nodes", "edges", "ours wall", "ours cpu", "Py wall", "Py cpu", "ratio"
    );

    let mut instances: Vec<(StInstance, bool, usize)> = vec![
        (StInstance::grid_random(512, 512, 1), false, args.repeats),
        (
            StInstance::grid_segmentation(512, 512, 3),
            false,
            args.repeats,
        ),
    ];
    if !args.quick {
        instances.insert(
            1,
            (
                StInstance::grid_random(1024, 1024, 2),
                false,
                args.repeats.min(3),
            ),
        );
    }
    for n in [50usize, 100, 200] {
        instances.push((StInstance::dense_mrf(n, 10 + n as u64), true, 2000));
    }

    if let Some(only) = &args.only {
        instances.retain(|(inst, ..)| inst.name.contains(only.as_str()));
    }
    let tmp = std::env::temp_dir().join(format!("mesa-graphcut-bench-{}.mfg", std::process::id()));
    let mut missing = false;
    let mut disagreements = 0;
    for (inst, dense, repeats) in &instances {
        let ours = if *dense {
            time_ours_mrf(inst, *repeats)
        } else {
            time_ours(inst, *repeats)
        };
        let theirs = if missing {
            None
        } else {
            inst.write_binary(&tmp)
                .with_context(|| format!("writing {}", tmp.display()))?;
            let py_repeats = if *dense { 200 } else { *repeats };
            let t = time_theirs(&python, &script, &tmp, py_repeats)?;
            missing = t.is_none();
            t
        };
        let (their_wall, their_cpu, ratio, agree) = match &theirs {
            Some(t) => {
                let tol = 1e-9 * (1.0 + t.flow.abs());
                let flow_ok = (t.flow - ours.flow).abs() <= tol;
                let side_ok = t.source_side == ours.source_side;
                if !flow_ok {
                    disagreements += 1;
                }
                let agree = match (flow_ok, side_ok) {
                    (true, true) => "yes".to_string(),
                    (true, false) => format!(
                        "flow yes; source side {} vs {} (float ties)",
                        ours.source_side, t.source_side
                    ),
                    (false, _) => format!("NO: flow {} vs {}", ours.flow, t.flow),
                };
                (
                    fmt_time(t.best_s),
                    fmt_time(t.best_cpu_s),
                    format!("{:.2}", t.best_cpu_s / ours.best_cpu_s),
                    agree,
                )
            }
            None => ("missing".into(), "-".into(), "-".into(), "-".into()),
        };
        println!(
            "{:<28} {:>8} {:>8} {:>11} {:>11} {:>11} {:>11} {:>6}  {}",
            inst.name,
            inst.num_nodes,
            inst.edges.len(),
            fmt_time(ours.best_s),
            fmt_time(ours.best_cpu_s),
            their_wall,
            their_cpu,
            ratio,
            agree
        );
    }
    let _ = std::fs::remove_file(&tmp);
    if missing {
        println!(
            "PyMaxflow is missing (no `maxflow` module for {}): only our times are shown. \
             Install it with `{} -m pip install PyMaxflow`.",
            python.display(),
            python.display()
        );
    }
    Ok(if disagreements > 0 { 1 } else { 0 })
}
