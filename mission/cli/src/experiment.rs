//! `mission experiment NAME --out DIR`: the command line over the `deformo-experiments` library
//! (the paper's Sec. VI). It picks the runner, prints each experiment's report as it completes
//! and maps a refusal to bad input (exit status 2).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use experiments::{ExperimentError, Name, Options, Runner};

use crate::progress::{Plain, Progress};

/// An experiment's name as the command line spells it ([`Name::dir`]), with [`Name::about`] as
/// its help.
#[derive(Clone, Copy, Debug)]
pub struct NameArg(Name);

impl clap::ValueEnum for NameArg {
    fn value_variants<'a>() -> &'a [Self] {
        // `Name::ALL`, each wrapped (`array::map` is not available in a const).
        const ALL: [NameArg; Name::ALL.len()] = {
            let mut all = [NameArg(Name::All); Name::ALL.len()];
            let mut i = 0;
            while i < all.len() {
                all[i] = NameArg(Name::ALL[i]);
                i += 1;
            }
            all
        };
        &ALL
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(self.0.dir()).help(self.0.about()))
    }
}

/// `mission experiment NAME --out DIR [--seed S] [--quick] [--distributed]`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which experiment (`all` runs every one).
    #[arg(value_enum)]
    name: NameArg,
    /// Parent directory: each experiment writes into OUT/NAME/.
    #[arg(long)]
    out: PathBuf,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The reduced form used by the test suite (fewer steps, trials and sweep points).
    #[arg(long)]
    quick: bool,
    /// Run the teams through the networked runtime instead of the centralized simulator.
    #[arg(long)]
    distributed: bool,
}

/// The subcommand's entry point.
pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    let name = args.name.0;
    let runner = if args.distributed {
        Runner::Runtime {
            // The runtime runs are `mission run` of this very binary.
            mission_bin: std::env::current_exe().context("locating the mission binary")?,
            scratch: args.out.join(format!("{}-runtime-runs", name.dir())),
        }
    } else {
        Runner::Centralized
    };
    let opts = Options { out: args.out, seed: args.seed, quick: args.quick, runner };
    // The experiments `run` goes through, in its order, for the bar's message.
    let names = if name == Name::All { Name::EACH.to_vec() } else { vec![name] };
    let progress = Progress::new(names.len(), Plain::Nothing);
    let mut next = names.iter().map(|n| n.dir());
    progress.start(next.next().unwrap_or_default());
    experiments::run(name, &opts, |report| {
        progress.print(&report.to_string());
        progress.done();
        progress.start(next.next().unwrap_or_default());
    })
    .map_err(|e| match e {
        ExperimentError::Refused(msg) => anyhow::Error::new(crate::BadInput(msg)),
        other => anyhow::Error::new(other),
    })?;
    Ok(ExitCode::SUCCESS)
}
