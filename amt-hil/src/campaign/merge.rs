//! `amt-hil campaign merge DIR...`: the shards of one campaign (`--shard I/N`, run on
//! other machines or as the tasks of a Slurm array or a Kubernetes indexed Job) joined
//! into the campaign's report, case for case the one an unsharded run writes.

use std::path::PathBuf;

use clap::Parser;
use hil_rt::process::ExitCode;

use super::output::{self, CampaignReport, CaseSummary};
use super::{CampaignError, Shard};

/// The second argument that merges shard folders: `amt-hil campaign merge DIR...`.
pub const MERGE_COMMAND: &str = "merge";

/// Joins the folders of a sharded campaign's slices into one campaign report.
#[derive(Debug, Parser)]
#[command(name = "amt-hil campaign merge", version)]
pub struct MergeCli {
    /// The shards' campaign folders (each with its campaign.json), every slice once.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where the merged campaign.json, campaign.md and junit.xml go.
    #[arg(long, default_value = "out/campaign")]
    pub out: PathBuf,
}

fn refuse(path: &std::path::Path, reason: impl Into<String>) -> CampaignError {
    CampaignError::Path {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Reads the shards' reports and joins them: every slice of the same campaign (same
/// scenarios, same files, same commit) exactly once; the cases in the campaign's order.
pub fn merge(dirs: &[PathBuf]) -> Result<CampaignReport, CampaignError> {
    let mut shards: Vec<(PathBuf, CampaignReport)> = Vec::new();
    for dir in dirs {
        let path = dir.join("campaign.json");
        let text = std::fs::read_to_string(&path).map_err(|e| refuse(&path, e.to_string()))?;
        let report: CampaignReport =
            serde_json::from_str(&text).map_err(|e| refuse(&path, e.to_string()))?;
        shards.push((path, report));
    }
    let Some((first_path, first)) = shards.first().cloned() else {
        return Err(refuse(&PathBuf::from("."), "no shard folders given"));
    };
    let count = first.shard.map_or(1, |s| s.count);
    let mut seen = vec![false; count];
    for (path, report) in &shards {
        let Some(Shard { index, count: n }) = report.shard else {
            return Err(refuse(path, "not a shard (run with --shard I/N)"));
        };
        if n != count || report.total_cases != first.total_cases {
            return Err(refuse(
                path,
                format!("a slice of another campaign than {}", first_path.display()),
            ));
        }
        let same_files = report.scenarios.len() == first.scenarios.len()
            && report
                .scenarios
                .iter()
                .zip(&first.scenarios)
                .all(|(a, b)| a.name == b.name && a.sha256 == b.sha256);
        let same_configs = report.sets == first.sets && report.configs == first.configs;
        if !same_files || !same_configs || report.commit != first.commit {
            return Err(refuse(
                path,
                format!(
                    "its scenario files, overrides, configurations or commit differ from {}'s",
                    first_path.display()
                ),
            ));
        }
        if std::mem::replace(&mut seen[index], true) {
            return Err(refuse(
                path,
                format!("shard {index}/{count} is given twice"),
            ));
        }
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(refuse(
            &first_path,
            format!("shard {missing}/{count} is missing"),
        ));
    }
    let mut cases: Vec<_> = shards.iter().flat_map(|(_, r)| r.cases.clone()).collect();
    cases.sort_by_key(|c| c.index);
    let mut merged = first;
    merged.shard = None;
    merged.interrupted = shards.iter().any(|(_, r)| r.interrupted);
    merged.wall_s = shards.iter().map(|(_, r)| r.wall_s).fold(0.0, f64::max);
    merged.summary = CaseSummary::of(&cases);
    merged.distributions = output::distributions(&cases);
    merged.cases = cases;
    Ok(merged)
}

/// Parses `amt-hil campaign merge ARGS`, merges and writes; the exit code is the merged
/// campaign's (0 only when every case passed).
pub fn main_with_args(args: Vec<std::ffi::OsString>) -> ExitCode {
    let args = std::iter::once(std::ffi::OsString::from("amt-hil campaign merge"))
        .chain(args.into_iter().skip(2));
    let cli = match MergeCli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => return crate::cli::clap_exit(&e),
    };
    let merged = merge(&cli.dirs).and_then(|report| {
        std::fs::create_dir_all(&cli.out).map_err(|source| CampaignError::Write {
            what: format!("creating {}", cli.out.display()),
            source,
        })?;
        output::write_all(&report, &cli.out).map(|written| (report, written))
    });
    match merged {
        Ok((report, written)) => {
            print!("{}", output::summary_text(&report));
            for path in written {
                println!("wrote {}", path.display());
            }
            report.exit_code()
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::Config
        }
    }
}
