//! Progress bars of the long jobs: `NAME [bar] pos/len (elapsed, eta)`.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar for `total` steps of the job `name`.
pub fn progress_bar(name: &str, total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    let template = format!("{name} {{bar:30}} {{pos}}/{{len}} ({{elapsed}}, eta {{eta}})");
    bar.set_style(ProgressStyle::with_template(&template).expect("a valid template"));
    bar
}
