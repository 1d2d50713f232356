//! `autopilot review FLIGHT.mcap [--plots DIR] [--html FILE] [--json]`: the review as a command.
//!
//! Prints the summary ([`super::ReviewReport`]'s text, or its JSON with `--json`) on stdout;
//! says what it wrote on stderr. A cut-off file (a killed autopilot) is reviewed as far as it
//! reads, and the report says it was cut off; a file that is not an MCAP flight log, empty or
//! damaged is an error naming the file.

use std::path::PathBuf;

use anyhow::{Context, Result};

use super::{load, write_html, write_plots, ReviewReport};

/// Arguments of `autopilot review`.
#[derive(Debug, Clone, clap::Args)]
#[command(
    about = "Review a flight log: summary, errors, events, anomalies; plots and an HTML report",
    after_help = "Examples:\n  autopilot review ~/.local/state/autopilot/logs/flight-20261213T120000Z-p4242-1.mcap\n  autopilot review flight.mcap --plots plots/ --html review.html\n  autopilot review flight.mcap --json | jq .estimator_position_error.horizontal.rms"
)]
pub struct ReviewArgs {
    /// The flight log (an MCAP file written by the autopilot; a cut-off one is read as far as
    /// it goes).
    pub file: PathBuf,
    /// Write PNG plots into this directory (created if needed).
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Write one self-contained HTML report (tables and plots) to this file.
    #[arg(long, value_name = "FILE")]
    pub html: Option<PathBuf>,
    /// Print the summary as JSON (for scripts) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Runs the review; the report it printed.
pub fn run(args: &ReviewArgs) -> Result<ReviewReport> {
    let log = load(&args.file)?;
    let report = ReviewReport::from_log(&log);
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).context("serializing the report")?
        );
    } else {
        print!("{report}");
    }
    let mut plots = Vec::new();
    let mut scratch = None;
    if let Some(dir) = &args.plots {
        plots = write_plots(&log, dir)?;
        eprintln!("review: {} plots in {}", plots.len(), dir.display());
    } else if args.html.is_some() {
        // The page embeds the plots; draw them somewhere to be removed after.
        let dir = std::env::temp_dir().join(format!("autopilot-review-{}", std::process::id()));
        plots = write_plots(&log, &dir)?;
        scratch = Some(dir);
    }
    if let Some(html) = &args.html {
        if let Some(parent) = html.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        write_html(&report, &plots, html)?;
        eprintln!("review: report in {}", html.display());
    }
    if let Some(dir) = scratch {
        let _ = std::fs::remove_dir_all(dir);
    }
    if let Some(why) = &report.cut_off {
        eprintln!(
            "review: warning: {} was cut off: {why}",
            args.file.display()
        );
    }
    Ok(report)
}
