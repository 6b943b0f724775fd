//! `bb8`: the command-line tool of the bb8 workspace.
//!
//! `main` parses the command line with clap, dispatches to one module per
//! subcommand and turns every failure into one stderr line `error: <what>`:
//! exit code 2 for usage errors, 1 for runtime errors, 0 on success.
//!
//! A new subcommand is one module with an `Args` struct and a `run`
//! function, one [`Command`] variant and one arm in [`dispatch`].
#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod align_gradient;
mod assets;
mod box_depth;
mod error;
mod eval;
mod eval_report;
mod fig6;
mod fit_verifier;
mod light;
mod occlusion;
mod overlay;
mod predict;
mod range_choice;
mod refine_kind;
mod score;
mod synth;
mod table;
mod table1;
mod train;

use std::io::Write;
use std::process::ExitCode;

use clap::error::ErrorKind;
use clap::{CommandFactory, Parser, Subcommand};

use crate::error::CliError;

/// Exit code of a runtime error.
const EXIT_RUNTIME_ERROR: u8 = 1;

/// Exit code of a usage error (clap's).
const EXIT_USAGE_ERROR: u8 = 2;

/// The command line.
#[derive(Debug, Parser)]
#[command(
    name = "bb8",
    version,
    about = "bb8: 6D object pose from one colour image (BB8, Rad & Lepetit, ICCV 2017), in Rust",
    long_about = "bb8: 6D object pose from one colour image (BB8, Rad & Lepetit, ICCV 2017), in Rust.\n\n\
                  Datasets and results files follow the BOP conventions: lengths in mm, poses map \
                  model to camera (x_cam = R x_model + t).",
    after_help = "Example:\n  bb8 score --dataset testdata/lmo --results testdata/bop-golden/megapose_lmo-dev.csv\n\n\
                  Run 'bb8 <COMMAND> --help' for the options of a command."
)]
struct Cli {
    /// What to do.
    #[command(subcommand)]
    command: Command,
}

/// The subcommands, one module each.
#[derive(Debug, Subcommand)]
enum Command {
    /// Run a weights set on every target image of a BOP split, write a BOP19 results CSV and score it
    Eval(eval::EvalArgs),
    /// Fit a weights set's candidate verifier on synthetic frames and write the set with it
    FitVerifier(fit_verifier::FitVerifierArgs),
    /// Estimate the poses of objects in images (one, several or a folder): JSON and overlay pictures
    Predict(predict::PredictArgs),
    /// Score a BOP19 results CSV against a BOP dataset split (AR_MSSD, AR_MSPD, ADD(-S), 2D projection, 5cm5°)
    Score(score::ScoreArgs),
    /// Render a synthetic training set from object meshes, in BOP layout, with a contact sheet
    Synth(synth::SynthArgs),
    /// The paper's Table 1 on held-out synthetic frames: Direct vs BB, and the symmetry ablation
    Table1(table1::Table1Args),
    /// Train every net for some objects from their meshes, on synthetic renders; writes a weights file
    Train(train::TrainArgs),
}

/// Runs one subcommand, writing its report to `out`.
fn dispatch(command: &Command, out: &mut dyn Write) -> Result<(), CliError> {
    match command {
        Command::Eval(args) => eval::run(args, out),
        Command::FitVerifier(args) => fit_verifier::run(args, out),
        Command::Predict(args) => predict::run(args, out),
        Command::Score(args) => score::run(args, out),
        Command::Synth(args) => synth::run(args, out),
        Command::Table1(args) => table1::run(args, out),
        Command::Train(args) => train::run(args, out),
    }
}

/// `text` on one line: line breaks become spaces, blank lines disappear.
fn one_line(text: &str) -> String {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

/// A clap usage error as one line. clap renders the message, an indented
/// detail list, a blank line, `Usage: …` and a `--help` hint; the usage
/// block is dropped and the rest joined.
fn usage_error_line(rendered: &str) -> String {
    let mut lines = Vec::new();
    let mut in_usage = false;
    for line in rendered.lines().map(str::trim) {
        if line.starts_with("Usage:") {
            in_usage = true;
        } else if line.starts_with("For more information") {
            in_usage = false;
        }
        if !in_usage && !line.is_empty() {
            lines.push(line);
        }
    }
    let joined = lines.join(" ");
    if joined.starts_with("error:") {
        joined
    } else {
        format!("error: {joined}")
    }
}

/// The error for `bb8` without a command: the commands there are.
fn missing_command_message() -> String {
    let names: Vec<String> = Cli::command()
        .get_subcommands()
        .map(|c| c.get_name().to_string())
        .collect();
    format!(
        "no command given (commands: {}); try 'bb8 --help'",
        names.join(", ")
    )
}

/// Prints `error: <what>` on stderr, on one line.
fn print_error(what: &str) {
    // Nothing else can be done if stderr itself is gone.
    let _ = writeln!(std::io::stderr().lock(), "error: {}", one_line(what));
}

fn main() -> ExitCode {
    // A panic is a bug; it still reports on one line, without a backtrace.
    std::panic::set_hook(Box::new(|info| {
        print_error(&format!("internal error (a bug in bb8): {info}"));
    }));

    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            // clap would print the whole help as the "error".
            print_error(&missing_command_message());
            return ExitCode::from(EXIT_USAGE_ERROR);
        }
        Err(e) if e.use_stderr() => {
            let line = usage_error_line(&e.render().to_string());
            let _ = writeln!(std::io::stderr().lock(), "{line}");
            return ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(EXIT_USAGE_ERROR));
        }
        Err(e) => {
            // --help and --version: clap's own text, on stdout.
            return match e.print() {
                Ok(()) => ExitCode::SUCCESS,
                Err(io) => {
                    print_error(&format!("<stdout>: {io}"));
                    ExitCode::from(EXIT_RUNTIME_ERROR)
                }
            };
        }
    };

    let result = std::panic::catch_unwind(|| {
        let stdout = std::io::stdout();
        let mut out = stdout.lock();
        dispatch(&cli.command, &mut out)
    });
    match result {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(e)) => {
            print_error(&e.to_string());
            ExitCode::from(EXIT_RUNTIME_ERROR)
        }
        // The panic hook has printed the message.
        Err(_) => ExitCode::from(EXIT_RUNTIME_ERROR),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clap_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn missing_command_lists_the_commands() {
        let e = Cli::try_parse_from(["bb8"]).err().map(|e| e.kind());
        assert_eq!(e, Some(ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand));
        assert_eq!(
            missing_command_message(),
            "no command given (commands: eval, fit-verifier, predict, score, synth, table1, train); try 'bb8 --help'"
        );
    }

    #[test]
    fn one_line_joins_lines() {
        assert_eq!(one_line("a\n\n  b\nc "), "a b c");
    }

    #[test]
    fn usage_error_drops_the_usage_block() {
        let rendered = "error: the following required arguments were not provided:\n  \
                        --results <CSV>\n\nUsage: bb8 score --dataset <DIR> --results <CSV>\n\n\
                        For more information, try '--help'.\n";
        assert_eq!(
            usage_error_line(rendered),
            "error: the following required arguments were not provided: --results <CSV> \
             For more information, try '--help'."
        );
    }

    #[test]
    fn real_usage_error_is_one_line() {
        let e = Cli::try_parse_from(["bb8", "score", "--dataset", "x"])
            .err()
            .map(|e| (e.use_stderr(), e.exit_code(), e.render().to_string()));
        let (use_stderr, code, rendered) = e.unwrap();
        assert!(use_stderr);
        assert_eq!(code, 2);
        let line = usage_error_line(&rendered);
        assert!(line.starts_with("error: "), "{line}");
        assert!(line.contains("--results"), "{line}");
        assert!(!line.contains('\n'));
        assert!(!line.contains("Usage:"), "{line}");
    }
}
