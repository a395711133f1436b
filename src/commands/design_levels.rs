//! `lantern design levels`: whether the study's fast level can steer its search. The same designs
//! (the paper's, the config's Latin hypercube, the best of an earlier search's log) are scored at
//! the fast and the full level; the fast level steers well when it ranks their Cramer-Rao bounds as
//! the full one does (Spearman's rho) and couples the same light (throughput).

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::Args;
use lantern_design::evaluation_log::read_csv;
use lantern_design::{DesignConfig, DesignStudy, FiguresOfMerit, latin_hypercube, spearman};
use serde_json::json;

use super::design::write_text;
use crate::cli_error::CliError;
use crate::plot::{LineAxes, Series, line_plot};
use crate::port_cache::PortCacheArgs;
use crate::progress::progress_bar;

/// Spearman's rho of the two levels' bounds that a fast level must reach to steer the search.
pub const MIN_RANK_CORRELATION: f64 = 0.9;
/// The largest difference of flat throughput the two levels may show on one design.
pub const MAX_THROUGHPUT_DIFFERENCE: f64 = 0.01;

#[derive(Args)]
pub struct LevelsArgs {
    /// Design study (TOML), e.g. examples/design-19port.toml.
    #[arg(long)]
    pub config: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Designs drawn from the config's Latin hypercube (its `[sweep] seed`).
    #[arg(long, default_value_t = 16)]
    pub samples: usize,
    /// An earlier search's evaluations.csv, whose --best lowest objectives are added.
    #[arg(long)]
    pub search_log: Option<PathBuf>,
    #[arg(long, default_value_t = 5)]
    pub best: usize,
    #[command(flatten)]
    pub cache: PortCacheArgs,
}

/// One design at both levels.
struct Scored {
    source: String,
    values: Vec<f64>,
    fast: Result<FiguresOfMerit, String>,
    full: Result<FiguresOfMerit, String>,
}

pub fn levels(args: &LevelsArgs) -> Result<(), CliError> {
    let config = DesignConfig::load(&args.config)?;
    let origin = args.config.display().to_string();
    // Only figures are compared here: no objective, so no throughput floor.
    let study = DesignStudy::from_config(&config, &origin)?;
    let names: Vec<String> = config.free.iter().map(|f| f.parameter.to_string()).collect();
    // The paper's design, the search's best, then the sweep: a run stopped early has the hardest
    // designs to rank (the best, close together) already in levels.csv.
    let mut points = vec![("paper".to_string(), study.space.base_coordinates())];
    if let Some(path) = &args.search_log {
        let mut rows: Vec<_> = read_csv(path, &names)?
            .into_iter()
            .filter(|e| e.status == "ok" && e.objective.is_finite())
            .collect();
        rows.sort_by(|a, b| a.objective.total_cmp(&b.objective));
        rows.dedup_by(|a, b| a.u == b.u);
        // Not the paper's design again (a search starts there).
        let best: Vec<_> = rows
            .into_iter()
            .filter(|e| e.u != points[0].1)
            .take(args.best)
            .map(|e| (format!("search {}", e.index), e.u))
            .collect();
        points.extend(best);
    }
    let drawn = latin_hypercube(args.samples, study.space.dimension(), config.sweep.seed);
    points.extend(drawn.into_iter().enumerate().map(|(i, u)| (format!("sweep {i}"), u)));
    std::fs::create_dir_all(&args.out).map_err(|e| CliError::io(&args.out, e))?;
    let cache = args.cache.dir();
    let table_path = args.out.join("levels.csv");
    let header = String::from("source,")
        + &names.join(",")
        + ",fast_crb_rad,fast_throughput,full_crb_rad,full_throughput,status\n";
    let io = |e| CliError::io(&table_path, e);
    let mut table = std::fs::File::create(&table_path).map_err(io)?;
    table.write_all(header.as_bytes()).map_err(io)?;
    let bar = progress_bar("design levels", 2 * points.len() as u64);
    let mut scored = Vec::with_capacity(points.len());
    for (source, u) in points {
        let design = study.space.design(&u);
        let at = |fidelity| {
            let f = study.figures(&design, fidelity, cache.as_deref(), &|| {});
            bar.inc(1);
            f.map_err(|e| e.to_string())
        };
        let fast = at(&config.fidelity.fast);
        let full = at(&config.fidelity.full);
        let s = Scored {
            source,
            values: study.space.values(&u),
            fast,
            full,
        };
        // Row by row, so that a long run shows (and keeps) what it has measured.
        table.write_all(table_row(&s).as_bytes()).map_err(io)?;
        scored.push(s);
    }
    bar.finish_and_clear();
    let both: Vec<(&Scored, FiguresOfMerit, FiguresOfMerit)> = scored
        .iter()
        .filter_map(|s| Some((s, *s.fast.as_ref().ok()?, *s.full.as_ref().ok()?)))
        .collect();
    let failed = scored.len() - both.len();
    // A fast level that cannot build a design the full level builds cannot steer the search there.
    let failed_fast_only = scored.iter().filter(|s| s.fast.is_err() && s.full.is_ok()).count();
    let failed_full = scored.iter().filter(|s| s.full.is_err()).count();
    let fast_crb: Vec<f64> = both.iter().map(|(_, f, _)| f.crb_rad).collect();
    let full_crb: Vec<f64> = both.iter().map(|(_, _, f)| f.crb_rad).collect();
    // Too few designs to rank leave rho undefined: reported as null, and no steering.
    let rho = spearman(&fast_crb, &full_crb).ok();
    let (worst_throughput, worst_source) = both
        .iter()
        .map(|(s, fast, full)| ((fast.throughput - full.throughput).abs(), s.source.as_str()))
        .fold((0.0, ""), |a, b| if b.0 > a.0 { b } else { a });
    let steers = rho.is_some_and(|r| r >= MIN_RANK_CORRELATION)
        && worst_throughput <= MAX_THROUGHPUT_DIFFERENCE
        && failed_fast_only == 0;
    plot_ranking(&args.out.join("levels.png"), &both)?;
    let summary = json!({
        "config": args.config,
        "fast": config.fidelity.fast.describe(),
        "full": config.fidelity.full.describe(),
        "designs": both.len(),
        "failed_at_a_level": failed,
        "failed_at_the_fast_level_only": failed_fast_only,
        "failed_at_the_full_level": failed_full,
        "crb_rank_correlation": rho,
        "worst_throughput_difference": worst_throughput,
        "worst_throughput_design": worst_source,
        "min_rank_correlation": MIN_RANK_CORRELATION,
        "max_throughput_difference": MAX_THROUGHPUT_DIFFERENCE,
        "fast_level_steers": steers,
    });
    let json_path = args.out.join("levels.json");
    write_text(&json_path, &serde_json::to_string_pretty(&summary).expect("serialises"))?;
    let rho_text = rho.map_or("undefined (fewer than 3 designs ranked)".to_string(), |r| {
        format!("{r:.3}")
    });
    println!(
        "{} designs at both levels ({failed} failed at one, {failed_fast_only} at the fast level only): \
         CRB rank correlation {rho_text} (needs >= {MIN_RANK_CORRELATION}), \
         worst throughput difference {worst_throughput:.4} ({worst_source}; needs <= {MAX_THROUGHPUT_DIFFERENCE}): \
         the fast level {} the search",
        both.len(),
        if steers { "can steer" } else { "cannot steer" }
    );
    println!("wrote {}, levels.csv and levels.png", json_path.display());
    Ok(())
}

/// One design's line of levels.csv: its source, parameters, both levels' bound and throughput
/// (empty where a level failed) and the status.
fn table_row(s: &Scored) -> String {
    let cell = |f: &Result<FiguresOfMerit, String>| match f {
        Ok(f) => format!("{},{}", f.crb_rad, f.throughput),
        Err(_) => ",".to_string(),
    };
    let status = match (&s.fast, &s.full) {
        (Ok(_), Ok(_)) => "ok".to_string(),
        (Err(e), Ok(_)) => format!("fast: {e}"),
        (Ok(_), Err(e)) => format!("full: {e}"),
        (Err(a), Err(b)) => format!("fast: {a}; full: {b}"),
    }
    .replace(',', ";");
    let values: Vec<String> = s.values.iter().map(|v| v.to_string()).collect();
    format!(
        "{},{},{},{},{status}\n",
        s.source,
        values.join(","),
        cell(&s.fast),
        cell(&s.full)
    )
}

/// Both levels' bounds with the designs in the full level's order: where the fast curve is not
/// monotone, the fast level ranks those designs the other way.
fn plot_ranking(path: &Path, both: &[(&Scored, FiguresOfMerit, FiguresOfMerit)]) -> Result<(), CliError> {
    let mut order: Vec<usize> = (0..both.len()).collect();
    order.sort_by(|&a, &b| both[a].2.crb_rad.total_cmp(&both[b].2.crb_rad));
    let series = |name: &str, pick: &dyn Fn(usize) -> f64| Series {
        name: name.into(),
        points: order
            .iter()
            .enumerate()
            .map(|(r, &i)| ((r + 1) as f64, pick(i)))
            .filter(|(_, crb)| crb.is_finite())
            .collect(),
    };
    let axes = LineAxes {
        title: "Cramer-Rao bound of each design at both levels",
        x_label: "design, in order of the full level's bound",
        y_label: "CRB (rad RMS)",
        log_y: true,
    };
    line_plot(
        path,
        &axes,
        &[
            series("full level", &|i| both[i].2.crb_rad),
            series("fast level", &|i| both[i].1.crb_rad),
        ],
    )
}
