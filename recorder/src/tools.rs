//! The command-line tools over recordings: `rlilc report` and `rlilc export csv`.
//!
//! Exit codes: 0 done (also for an incomplete recording: what it holds is reported); 1 an output
//! could not be written; 2 the recording cannot be read (missing, not MCAP) or a bad option.

use crate::export;
use crate::read::{ReadError, Recording};
use crate::report::{self, ReportError, ReportOptions};
use rlilc_contract::cli::{EXIT_FAILURE, EXIT_USAGE};
use rlilc_contract::log_line;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `rlilc report`: a summary table and plots of a recording.
#[derive(Debug, Clone, clap::Args)]
pub struct ReportArgs {
    /// The recording (an MCAP file written by the recorder; an incomplete one works too).
    #[arg(value_name = "RUN.mcap")]
    pub recording: PathBuf,

    /// Directory for summary.txt and the plots. Default: <RUN>-report beside the recording.
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Iterations to plot over time, e.g. 0,1,9. Default: the first, second and last flown.
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    pub iterations: Option<Vec<u32>>,
}

/// `rlilc export csv`: one CSV per channel.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportCsvArgs {
    /// The recording.
    #[arg(value_name = "RUN.mcap")]
    pub recording: PathBuf,

    /// Directory for the CSV files. Default: <RUN>-csv beside the recording.
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// `<dir>/<stem><suffix>` beside `recording`.
fn beside(recording: &Path, suffix: &str) -> PathBuf {
    let stem =
        recording.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
    recording.with_file_name(format!("{stem}{suffix}"))
}

fn read(path: &Path, tool: &str) -> Result<Recording, ExitCode> {
    Recording::read(path).map_err(|e: ReadError| {
        log_line!("rlilc {tool}: {e}");
        ExitCode::from(EXIT_USAGE)
    })
}

/// Runs `rlilc report`.
pub fn report_main(args: ReportArgs) -> ExitCode {
    let recording = match read(&args.recording, "report") {
        Ok(r) => r,
        Err(code) => return code,
    };
    let out_dir = args.out.unwrap_or_else(|| beside(&args.recording, "-report"));
    let options = ReportOptions { iterations: args.iterations, out_dir: out_dir.clone() };
    match report::report(&recording, &args.recording, &options) {
        Ok(r) => {
            print!("{}", r.text);
            println!("  wrote {} files into {}", r.files.len(), out_dir.display());
            ExitCode::SUCCESS
        }
        Err(e @ ReportError::NoSuchIteration(..)) => {
            log_line!("rlilc report: {e}");
            ExitCode::from(EXIT_USAGE)
        }
        Err(e @ ReportError::Read(_)) => {
            log_line!("rlilc report: {e}");
            ExitCode::from(EXIT_USAGE)
        }
        Err(e) => {
            log_line!("rlilc report: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

/// Runs `rlilc export csv`.
pub fn export_csv_main(args: ExportCsvArgs) -> ExitCode {
    let recording = match read(&args.recording, "export") {
        Ok(r) => r,
        Err(code) => return code,
    };
    if let Some(why) = recording.incomplete() {
        log_line!("rlilc export: {} is incomplete: {why}; exporting what it holds", args.recording.display());
    }
    let out_dir = args.out.unwrap_or_else(|| beside(&args.recording, "-csv"));
    match export::export_csv(&recording, &out_dir) {
        Ok(files) => {
            for f in &files {
                println!("{:<22} {:>8} rows {:>4} columns  {}", f.topic, f.rows, f.columns, f.path.display());
            }
            println!("columns: docs/RECORDINGS.md");
            ExitCode::SUCCESS
        }
        Err(e @ export::ExportError::Content { .. }) => {
            log_line!("rlilc export: {e}");
            ExitCode::from(EXIT_USAGE)
        }
        Err(e) => {
            log_line!("rlilc export: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::beside;
    use std::path::Path;

    #[test]
    fn outputs_go_beside_the_recording() {
        assert_eq!(beside(Path::new("runs/a/run.mcap"), "-report"), Path::new("runs/a/run-report"));
        assert_eq!(beside(Path::new("x.mcap"), "-csv"), Path::new("x-csv"));
    }
}
