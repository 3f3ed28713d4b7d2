//! Subcommands of the `dock` binary.

mod eval;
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
    /// Compare a run's semantic map with the stocked store's ground truth (Tables II–IV).
    Eval(eval::Args),
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Library { command } => library::run(command),
        Command::Recognize(args) => recognize::run(args),
        Command::Eval(args) => eval::run(args),
    }
}
