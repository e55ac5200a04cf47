//! The command-line tools over recordings: `rlilc report` and `rlilc export csv`.
//!
//! Exit codes: 0 done (also for an incomplete or damaged recording: what it holds is reported,
//! and what was lost said in one line); 1 an output could not be written; 2 the recording cannot
//! be read (missing, not MCAP) or a bad option.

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
    /// The recording (an MCAP file written by the recorder; an incomplete or damaged one works
    /// too: what was lost is said).
    #[arg(value_name = "RUN.mcap")]
    pub recording: PathBuf,

    /// Directory for summary.txt and the plots. Default: <RUN>-report beside the recording.
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Iterations to plot over time, e.g. 0,1,9. Default: the first, second and last flown.
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    pub iterations: Option<Vec<u32>>,

    /// A fleet's recording: report this vehicle only. Default: every vehicle, each into its
    /// own directory <DIR>/<vehicle>.
    #[arg(long, value_name = "ID")]
    pub vehicle: Option<String>,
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

    /// Also write the idle and past-horizon rows of state.csv, command.csv and tracking.csv
    /// (their `phase` column tells them apart). Default: the flight rows only.
    #[arg(long)]
    pub all_rows: bool,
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
    // A fleet's recording is reported vehicle by vehicle, each as if recorded alone, each into a
    // directory named after it: a name no launcher gives (`../x`, a control character) is refused.
    let fleet = recording.vehicles();
    if let Some(e) = fleet.iter().find_map(|v| rlilc_contract::services::check_id("vehicle id", v).err()) {
        log_line!("rlilc report: {}: {e} (a recording's channel metadata)", args.recording.display());
        return ExitCode::from(EXIT_USAGE);
    }
    let views: Vec<(PathBuf, Recording)> = match (&args.vehicle, fleet.is_empty()) {
        (None, true) => vec![(out_dir, recording)],
        (Some(v), true) => {
            log_line!(
                "rlilc report: --vehicle {v}: {} holds one vehicle's run; drop --vehicle",
                args.recording.display()
            );
            return ExitCode::from(EXIT_USAGE);
        }
        (Some(v), false) => match recording.vehicle(v) {
            Some(view) => vec![(out_dir, view)],
            None => {
                log_line!(
                    "rlilc report: --vehicle {v}: {} holds the vehicles {}",
                    args.recording.display(),
                    fleet.join(", ")
                );
                return ExitCode::from(EXIT_USAGE);
            }
        },
        (None, false) => {
            fleet.iter().filter_map(|v| Some((out_dir.join(v), recording.vehicle(v)?))).collect()
        }
    };
    for (out_dir, view) in views {
        if let Some(vehicle) =
            view.run_metadata().and_then(|m| m.get("vehicle")).filter(|_| !fleet.is_empty())
        {
            println!("\nvehicle {}:", rlilc_contract::log::escape_controls(vehicle));
        }
        let options = ReportOptions { iterations: args.iterations.clone(), out_dir: out_dir.clone() };
        match report::report(&view, &args.recording, &options) {
            Ok(r) => {
                print!("{}", r.text);
                println!("  wrote {} files into {}", r.files.len(), out_dir.display());
            }
            Err(e @ (ReportError::NoSuchIteration(..) | ReportError::Read(_))) => {
                log_line!("rlilc report: {e}");
                return ExitCode::from(EXIT_USAGE);
            }
            Err(e) => {
                log_line!("rlilc report: {e}");
                return ExitCode::from(EXIT_FAILURE);
            }
        }
    }
    ExitCode::SUCCESS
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
    let options = export::ExportOptions { all_rows: args.all_rows };
    match export::export_csv(&recording, &out_dir, options) {
        Ok(files) => {
            for f in &files {
                let left_out = match f.left_out {
                    0 => String::new(),
                    n => format!(" ({n} idle or past-horizon rows left out: --all-rows)"),
                };
                println!(
                    "{:<22} {:>8} rows {:>4} columns  {}{left_out}",
                    f.topic,
                    f.rows,
                    f.columns,
                    f.path.display()
                );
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
