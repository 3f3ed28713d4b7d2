//! Progress of the long stages: an indicatif bar on a terminal, a plain line every few seconds
//! otherwise (CI logs and pipes get no control characters).

use super::Stage;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// How often a plain progress line is printed.
const PLAIN_EVERY: Duration = Duration::from_secs(10);

/// Prints the stage's name as it starts.
pub fn announce(stage: &Stage) {
    println!("== {stage}");
}

/// One stage's bar.
pub struct Bar {
    name: String,
    len: u64,
    bar: Option<ProgressBar>,
    last_line: Option<Instant>,
}

impl Bar {
    /// A bar of `len` steps of `unit` (e.g. "s", "jobs").
    pub fn new(name: &str, len: u64, unit: &str) -> Self {
        let bar = std::io::stdout().is_terminal().then(|| {
            let b = ProgressBar::new(len);
            let style = ProgressStyle::with_template(&format!(
                "{{prefix}} [{{bar:40}}] {{pos}}/{{len}} {unit} {{msg}} ({{elapsed}})"
            ))
            .unwrap_or_else(|_| ProgressStyle::default_bar());
            b.set_style(style.progress_chars("=> "));
            b.set_prefix(name.to_string());
            b.enable_steady_tick(Duration::from_millis(250));
            b
        });
        Self {
            name: name.to_string(),
            len,
            bar,
            last_line: None,
        }
    }

    /// Moves the bar to `pos` of a possibly changed `len`.
    pub fn set(&mut self, pos: u64, len: u64, msg: &str) {
        self.len = len;
        match &self.bar {
            Some(b) => {
                b.set_length(len);
                b.set_position(pos.min(len));
                b.set_message(msg.to_string());
            }
            None => {
                if self.last_line.is_none_or(|t| t.elapsed() >= PLAIN_EVERY) {
                    self.last_line = Some(Instant::now());
                    println!("  {}: {pos}/{len} {msg}", self.name);
                }
            }
        }
    }

    pub fn finish(self, msg: &str) {
        match self.bar {
            Some(b) => {
                b.set_position(self.len);
                b.finish_with_message(msg.to_string());
            }
            None => println!("  {}: {msg}", self.name),
        }
    }
}

/// The stage times, as the demo prints them at the end.
pub fn stage_table(times: &[(String, Duration)]) -> String {
    let mut s = String::from("stage times:\n");
    for (name, d) in times {
        s += &format!("  {name:<18} {:>8.1} s\n", d.as_secs_f64());
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stage_table_lists_every_stage_with_its_seconds() {
        let t = stage_table(&[
            ("store".into(), Duration::from_millis(1500)),
            ("drive (day 1)".into(), Duration::from_secs(90)),
        ]);
        assert!(t.contains("store"), "{t}");
        assert!(t.contains("1.5 s"), "{t}");
        assert!(t.contains("drive (day 1)"), "{t}");
        assert!(t.contains("90.0 s"), "{t}");
    }
}
