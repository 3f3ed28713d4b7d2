//! `robot upload --dock URL --token TOKEN LOG…`: sends finished segments to the dock through the
//! same client the robot uses after a tour, printing progress and each receipt.

use std::io::Write;
use std::path::PathBuf;

use crate::upload::{find_segments, upload_segments, Uploader, UploaderConfig};

/// Command-line arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Base URL of the dock, e.g. http://dock.local:8470.
    #[arg(long)]
    pub dock: String,
    /// This robot's token (from `dock robot add`).
    #[arg(long)]
    pub token: String,
    /// Keep local segments after the dock's receipt.
    #[arg(long)]
    pub keep: bool,
    /// Chunk size in KiB.
    #[arg(long, default_value_t = 1024)]
    pub chunk_kib: usize,
    /// Segment files (*.rlog) or run directories.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let paths = find_segments(&a.logs)?;
    if paths.is_empty() {
        anyhow::bail!("no segments (*.rlog) under the given paths");
    }
    let mut config = UploaderConfig::new(&a.dock, &a.token);
    config.chunk_bytes = a.chunk_kib.max(1) * 1024;
    let failed = send(config, &paths, a.keep)?;
    if failed > 0 {
        anyhow::bail!("{failed} of {} segments not uploaded", paths.len());
    }
    Ok(())
}

/// Uploads `paths`, printing progress and each receipt; returns how many failed (those stay
/// on disk for the next attempt). `robot drive --dock` sends its run through this too.
pub fn send(config: UploaderConfig, paths: &[PathBuf], keep: bool) -> anyhow::Result<usize> {
    let mut uploader = Uploader::new(config);
    let mut last: Option<(String, u64)> = None;
    let outcomes = upload_segments(&mut uploader, paths, keep, &mut |segment, p| {
        let pct = (p.offset * 100).checked_div(p.size).unwrap_or(100);
        let label = format!("{}/{}", segment.run_id, segment.segment_id);
        if last.as_ref() != Some(&(label.clone(), pct)) {
            eprint!("\r{label}: {pct:3}% of {} bytes", p.size);
            let _ = std::io::stderr().flush();
            last = Some((label, pct));
        }
    })?;
    eprintln!();
    let mut failed = 0;
    for o in &outcomes {
        let label = o.label();
        match &o.result {
            Ok(r) => println!(
                "{label}: stored durably={} size={} sha256={} at {} ms{}",
                r.stored_durably,
                r.size,
                r.sha256,
                r.stored_at_ms,
                if keep {
                    " (kept)"
                } else {
                    " (local copy deleted)"
                }
            ),
            Err(e) => {
                failed += 1;
                eprintln!("{label}: {e}; the segment stays for the next attempt");
            }
        }
    }
    Ok(failed)
}
