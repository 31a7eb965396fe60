//! `dfr completions SHELL` (a shell completion script) and the hidden `dfr man` (the man page
//! in roff), both generated from the command line's own definition so that they never drift
//! from it.

use std::io::Write as _;

use clap::Args;
use clap_complete::Shell;

/// Options of `dfr completions`.
#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    #[arg(value_enum)]
    shell: Shell,
}

/// Prints the completion script for `args.shell`.
pub fn completions(mut command: clap::Command, args: &CompletionsArgs) -> anyhow::Result<()> {
    let name = command.get_name().to_string();
    // Into memory first: the generators panic on a failed write, and `| head` is not an error.
    let mut script = Vec::new();
    clap_complete::generate(args.shell, &mut command, name, &mut script);
    print(&script)
}

/// Prints the man page of `command` (section 1, roff).
pub fn man(command: clap::Command) -> anyhow::Result<()> {
    let mut page = Vec::new();
    clap_mangen::Man::new(command).render(&mut page)?;
    print(&page)
}

/// Writes `bytes` to stdout; a reader that closed the pipe early ends the output quietly.
fn print(bytes: &[u8]) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(bytes).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}
