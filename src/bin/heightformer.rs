//! The `heightformer` command line: `detect`, `eval`, `draw`, `diff`, `info`,
//! `adapters` (defined in [`heightformer::cli::args`]).
//!
//! Exit status: 0 success; 1 a batch ran but some frames failed (each is
//! reported and skipped); 2 nothing could run (bad arguments, dataset root,
//! weights, output folder).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Result};
use clap::Parser;
use heightformer::cli::args::{Cli, Command, DetectArgs, DiffArgs, DrawArgs, EvalArgs, Verbosity};
use heightformer::cli::detect::{self, find_shipped, DetectOptions, SHIPPED_SAMPLES, SHIPPED_WEIGHTS};
use heightformer::cli::diff::{self, DiffOptions, DiffReference};
use heightformer::cli::draw::{self, DrawOptions};
use heightformer::cli::eval::{self, EvalOptions};
use heightformer::cli::frames::InputSpec;
use heightformer::cli::{batch_exit_code, failure_line, logging, FrameDetector, EXIT_FATAL, EXIT_FRAMES_FAILED, EXIT_OK};
use heightformer::gpu::GpuOptions;
use heightformer::model::Backend;

fn main() -> ExitCode {
    // clap prints help and usage errors itself (exit 0 and 2).
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Detect(a) => cmd_detect(a),
        Command::Eval(a) => cmd_eval(a),
        Command::Draw(a) => cmd_draw(a),
        Command::Diff(a) => cmd_diff(a),
        Command::Adapters => {
            for line in heightformer::gpu::list_adapters() {
                println!("{line}");
            }
            Ok(EXIT_OK)
        }
        Command::Info => heightformer::Gpu::new(&GpuOptions::from_env())
            .map(|gpu| {
                println!("{}", gpu.describe());
                EXIT_OK
            })
            .map_err(Into::into),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(EXIT_FATAL)
        }
    }
}

fn init_logging(v: &Verbosity) {
    logging::init(v.quiet, v.verbose as usize);
}

fn cmd_detect(a: DetectArgs) -> Result<u8> {
    init_logging(&a.verbosity);
    let mut paths = a.inputs.clone();
    if paths.is_empty() {
        paths = SHIPPED_SAMPLES.iter().filter_map(|s| find_shipped(s)).collect();
        if paths.is_empty() {
            bail!(
                "no input given and the shipped samples ({}) are not here; give an image \
                 with --calib, or a dataset root",
                SHIPPED_SAMPLES.join(", ")
            );
        }
        log::info!(
            "no input given: running on the shipped samples {}",
            paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        );
    }
    let weights = match &a.weights {
        Some(w) => w.clone(),
        None => find_shipped(SHIPPED_WEIGHTS).unwrap_or_else(|| PathBuf::from(SHIPPED_WEIGHTS)),
    };
    let gpu = a.adapter.gpu_options();
    let opts = DetectOptions {
        inputs: a.input_spec(paths),
        out: a.out.clone(),
        weights: weights.clone(),
        score_threshold: a.score_threshold,
        draw_threshold: a.draw_threshold,
        pictures: !a.no_pictures,
        protocol: a.protocol.into(),
        quiet: a.verbosity.quiet,
    };
    let backend = a.backend.into();
    let summary = detect::run(&opts, || open_detector(&weights, backend, &gpu))?;
    if !opts.quiet {
        println!("{summary}");
    } else if summary.frames_failed > 0 {
        eprintln!("{}", failure_line(summary.frames_failed, summary.frames));
    }
    Ok(batch_exit_code(&summary.failures))
}

/// Checks a weights folder before any GPU work, naming what is missing.
fn check_weights(dir: &Path) -> Result<()> {
    if !dir.is_dir() {
        bail!(
            "{}: weights folder does not exist (expected manifest.json and model.safetensors; \
             --weights DIR)",
            dir.display()
        );
    }
    for f in ["manifest.json", "model.safetensors"] {
        if !dir.join(f).is_file() {
            bail!("{}: missing from the weights folder", dir.join(f).display());
        }
    }
    Ok(())
}

/// The network behind `detect`: the engine's `Detector::load(&gpu, weights)`,
/// driven through [`FrameDetector`].
fn open_detector(weights: &Path, backend: Backend, gpu: &GpuOptions) -> Result<Box<dyn FrameDetector>> {
    check_weights(weights)?;
    if backend == Backend::OnnxRuntime {
        return Ok(Box::new(heightformer::cli::onnxruntime_detector(weights)?));
    }
    // The model is read and checked before the GPU starts.
    let wt = heightformer::model::Weights::load(weights)?;
    let gpu = std::sync::Arc::new(open_gpu(gpu)?);
    Ok(Box::new(heightformer::model::Detector::build(&gpu, &wt)?))
}

/// The GPU; on a Debian machine with no Vulkan driver at all, when run from
/// the source tree as root or with sudo, Mesa's CPU driver is installed first
/// (`scripts/install-system.sh`, saying so; `HEIGHTFORMER_NO_INSTALL=1`
/// turns this off).
fn open_gpu(opts: &GpuOptions) -> Result<heightformer::Gpu> {
    match heightformer::Gpu::new(opts) {
        Err(heightformer::gpu::GpuError::NoAdapter(why)) if heightformer::gpu::list_adapters().is_empty() => {
            let Some(script) = driver_installer() else {
                bail!("no GPU adapter found{why}");
            };
            eprintln!("no Vulkan driver on this machine: installing Mesa's lavapipe with {} (apt-get) ...", script.display());
            let status = std::process::Command::new("bash").arg(&script).status();
            if !status.as_ref().is_ok_and(|s| s.success()) {
                bail!("no GPU adapter found{why}; installing the driver with {} failed ({status:?})", script.display());
            }
            eprintln!("driver installed; starting the GPU");
            Ok(heightformer::Gpu::new(opts)?)
        }
        r => Ok(r?),
    }
}

/// `scripts/install-system.sh` where this machine can run it: Debian with
/// apt-get, as root or with password-less sudo.
fn driver_installer() -> Option<PathBuf> {
    if std::env::var_os("HEIGHTFORMER_NO_INSTALL").is_some() || !Path::new("/etc/debian_version").is_file() {
        return None;
    }
    let ok = |cmd: &str, args: &[&str]| std::process::Command::new(cmd).args(args).output().is_ok_and(|o| o.status.success());
    let root = std::process::Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    if !ok("apt-get", &["--version"]) || !(root || ok("sudo", &["-n", "true"])) {
        return None;
    }
    find_shipped("scripts/install-system.sh")
}

fn cmd_eval(a: EvalArgs) -> Result<u8> {
    init_logging(&a.verbosity);
    let opts = EvalOptions {
        pred: a.pred,
        gt: a.gt,
        format: a.format.map(Into::into),
        ids: a.ids.map(|i| i.0),
        out: a.out,
        write_scored: a.write_scored,
        protocol: a.protocol.into(),
        quiet: a.verbosity.quiet,
    };
    let outcome = eval::run(&opts)?;
    if !opts.quiet {
        print!("{}", outcome.report);
        println!("report     {}", outcome.json_path.display());
    }
    if outcome.frames_failed > 0 {
        eprintln!("{} (left out of the report)", failure_line(outcome.frames_failed, outcome.frames_failed + outcome.report.frames));
    }
    Ok(batch_exit_code(&outcome.failures))
}

fn cmd_diff(a: DiffArgs) -> Result<u8> {
    init_logging(&a.verbosity);
    check_weights(&a.weights)?;
    let opts = DiffOptions {
        input: a.input_spec(),
        weights: a.weights,
        reference: match a.reference {
            Some(path) if !a.against_onnxruntime => DiffReference::Dump { path, backend: a.backend.into() },
            _ => DiffReference::OnnxRuntime,
        },
        tolerance: a.tolerance,
        gpu: a.adapter.gpu_options(),
    };
    let outcome = diff::run(&opts)?;
    println!("{}", outcome.header);
    print!("{}", outcome.table);
    let failed = outcome.failed();
    if failed > 0 {
        eprintln!("{failed} of {} stages failed", outcome.diffs.len());
        return Ok(EXIT_FRAMES_FAILED);
    }
    println!("all {} stages pass", outcome.diffs.len());
    Ok(EXIT_OK)
}

fn cmd_draw(a: DrawArgs) -> Result<u8> {
    init_logging(&a.verbosity);
    let mut paths = a.roots;
    paths.extend(a.gt);
    let out = a.out;
    let opts = DrawOptions {
        inputs: InputSpec { paths, ids: a.ids.map(|i| i.0), ..InputSpec::default() },
        out: out.clone(),
        quiet: a.verbosity.quiet,
    };
    let summary = draw::run(&opts)?;
    if !opts.quiet {
        println!("{} frame(s), {} picture(s) in {}", summary.frames - summary.failures.len(), summary.pictures, out.display());
    }
    if !summary.failures.is_empty() {
        eprintln!("{}", failure_line(summary.failures.len(), summary.frames));
    }
    Ok(batch_exit_code(&summary.failures))
}
