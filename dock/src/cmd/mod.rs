//! Subcommands of the `dock` binary.

mod library;
mod recognize;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Template libraries.
    Library {
        #[command(subcommand)]
        command: library::LibraryCommand,
    },
    /// Classify photos against a template library (image level).
    Recognize(recognize::RecognizeArgs),
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Library { command } => library::run(command),
        Command::Recognize(args) => recognize::run(args),
    }
}
