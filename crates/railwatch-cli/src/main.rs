//! The `railwatch` command: a thin clap front end over the `railwatch` library.
//!
//! Each verb parses its options, calls one library function and prints what it
//! got. Exit codes: 0 all good; 1 some inputs failed (the others were processed
//! and the failures are listed at the end); 2 usage error.

mod args;
mod cmd;
mod progress;

use std::process::ExitCode;

use clap::Parser;

use args::{Cli, Command};

/// How a verb ended, mapped to the documented exit codes.
pub enum Outcome {
    /// Everything worked: exit 0.
    Ok,
    /// Some inputs failed; the rest were processed: exit 1.
    PartialFailure,
}

fn main() -> ExitCode {
    restore_sigpipe();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    init_tracing(cli.verbose, cli.quiet);
    if let Some(n) = cli.threads {
        if n == 0 {
            eprintln!("error: --threads must be at least 1 (omit it to use every core)");
            return ExitCode::from(2);
        }
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
        {
            eprintln!("error: cannot set up {n} threads: {e}");
            return ExitCode::from(2);
        }
    }
    let bars = progress::Bars::new(cli.quiet);
    let result = match cli.command {
        Command::Synth(a) => cmd::synth::run(a, &bars),
        Command::Train(a) => cmd::train::run(a, &bars),
        Command::Detect(a) => cmd::detect::run(a, &bars),
        Command::Eval(a) => cmd::eval::run(a, &bars),
        Command::Floors(a) => cmd::floors::run(a, &bars),
        Command::Keyframes(a) => cmd::keyframes::run(a, &bars),
        Command::Convert(a) => cmd::convert::run(a, &bars),
        Command::Demo(a) => cmd::demo::run(a, &bars),
        Command::Bench(a) => cmd::bench::run(a, &bars),
    };
    match result {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::PartialFailure) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            match e.downcast_ref::<cmd::UsageError>() {
                Some(_) => ExitCode::from(2),
                None => ExitCode::from(1),
            }
        }
    }
}

/// Lets a closed pipe end the program quietly, as for any Unix filter
/// (`railwatch eval --json | head`), instead of a panic in `println!`: Rust
/// ignores SIGPIPE by default, which turns the closed pipe into an error there.
fn restore_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any thread exists; SIG_DFL is a
    // valid disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// The error and its causes on one line, `a: b: c`, leaving out a cause whose text
/// the line already holds (library errors often print their source themselves).
fn error_text(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

fn init_tracing(verbose: u8, quiet: bool) {
    let level = match (quiet, verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "info",
        (false, 2) => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("RAILWATCH_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}
