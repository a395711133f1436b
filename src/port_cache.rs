//! The command line's choice of the beam-propagated port cache (`--cache-dir`, `--no-cache`),
//! shared by every command that propagates a lantern.

use std::path::PathBuf;

use clap::Args;

#[derive(Args, Debug, Clone, Default)]
pub struct PortCacheArgs {
    /// Cache of beam-propagated ports (default: $LANTERN_CACHE_DIR, else ~/.cache/lantern).
    #[arg(long)]
    pub cache_dir: Option<PathBuf>,
    /// Recompute every beam propagation, and store nothing.
    #[arg(long)]
    pub no_cache: bool,
}

impl PortCacheArgs {
    /// The cache folder: `--cache-dir`, else the default one; none with `--no-cache`.
    pub fn dir(&self) -> Option<PathBuf> {
        if self.no_cache {
            None
        } else {
            self.cache_dir
                .clone()
                .or_else(lantern_model::bpm_basis::default_cache_dir)
        }
    }
}
