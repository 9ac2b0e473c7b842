//! `tdsearch completions SHELL`: the shell completion script of this command line (clap_complete),
//! e.g. `tdsearch completions bash > /etc/bash_completion.d/tdsearch`.

use clap::CommandFactory;

/// Arguments of `tdsearch completions`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The shell to complete for.
    shell: clap_complete::Shell,
}

// By value: `main` dispatches every subcommand as `run(Args)`.
#[allow(clippy::needless_pass_by_value)]
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let mut cmd = crate::Cli::command();
    clap_complete::generate(args.shell, &mut cmd, "tdsearch", &mut std::io::stdout());
    Ok(())
}
