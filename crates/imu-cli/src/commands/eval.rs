//! `imu-cli eval`: the thesis's robot experiments (and our own scenarios) through the full
//! pipeline, scored against the simulator's exact truth.

use std::io::Write;

use anyhow::{Context, Result, bail};
use imu_sim::Scenario;
use imu_sim::eval::{EvalResult, Method, evaluate};

/// Run scenarios through the full pipeline (calibration at rest first, then the tracker) and
/// compare with the exact trajectory, for the thesis's method and for our best method.
///
/// Prints, per scenario, a table shaped like the thesis's (commanded vs estimated joint or Euler
/// angles at the table's time stamps, in degrees) and the RMSE and maximum error over the whole
/// run. Errors are measured against the true (smooth) trajectory, not the linear reference.
#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// Scenario name (see `imu-cli simulate --list`), or `all` for every scenario that has
    /// something to score (`chain32`, 32 modules at 1 kHz for 30 s, takes the longest).
    #[arg(long, default_value = "all")]
    pub scenario: String,
    /// Seed of the simulation (same seed, same numbers).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON array of {"scenario", "method", "rmse_deg", "max_deg"} instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(args: &EvalArgs) -> Result<()> {
    let names: Vec<String> = if args.scenario == "all" {
        imu_sim::scenario_names().map(str::to_string).collect()
    } else {
        vec![args.scenario.clone()]
    };
    let mut results: Vec<(Scenario, EvalResult, EvalResult)> = Vec::new();
    for name in &names {
        let scenario = Scenario::by_name(name, args.seed)?;
        if scenario.quantities.is_empty() {
            if args.scenario == "all" {
                continue;
            }
            bail!("scenario `{name}` has nothing to score (it is a rest recording)");
        }
        let thesis = evaluate(&scenario, args.seed, Method::Thesis)
            .with_context(|| format!("evaluating {name} with the thesis's method"))?;
        let best = evaluate(&scenario, args.seed, Method::Best)
            .with_context(|| format!("evaluating {name} with the best method"))?;
        results.push((scenario, thesis, best));
    }
    let mut out = std::io::stdout().lock();
    let text = if args.json {
        json(&results)
    } else {
        tables(&results)
    };
    // A closed pipe (e.g. `| head`) is not an error.
    let _ = out.write_all(text.as_bytes());
    Ok(())
}

fn json(results: &[(Scenario, EvalResult, EvalResult)]) -> String {
    let rows: Vec<serde_json::Value> = results
        .iter()
        .flat_map(|(_, t, b)| [t, b])
        .map(|r| {
            serde_json::json!({
                "scenario": r.scenario,
                "method": r.method.as_str(),
                "rmse_deg": round(r.rmse_deg),
                "max_deg": round(r.max_deg),
            })
        })
        .collect();
    let mut s = serde_json::to_string_pretty(&rows).unwrap_or_else(|_| "[]".into());
    s.push('\n');
    s
}

/// Four decimals: the numbers are reproducible to far better, and the output stays readable.
fn round(v: f64) -> f64 {
    (v * 1e4).round() / 1e4
}

fn cell(v: f64) -> String {
    if v.is_finite() {
        format!("{v:>8.2}")
    } else {
        format!("{:>8}", "–")
    }
}

/// Largest |a − b| over pairs of rows (degrees), NaN when there is nothing to compare.
fn stamp_error<'a>(rows: impl Iterator<Item = (&'a Vec<f64>, &'a Vec<f64>)>) -> f64 {
    let mut max = f64::NAN;
    for (a, b) in rows {
        for (x, y) in a.iter().zip(b) {
            let d = (x - y).abs();
            if d.is_finite() && (max.is_nan() || d > max) {
                max = d;
            }
        }
    }
    max
}

fn tables(results: &[(Scenario, EvalResult, EvalResult)]) -> String {
    let mut s = String::new();
    for (sc, thesis, best) in results {
        s += &format!("## {} — {}\n\n", sc.name, sc.description);
        s += &format!("{:<26}", "t (s)");
        for t in &sc.table_times_s {
            s += &cell(t - sc.table_offset_s);
        }
        s += "\n";
        for (i, q) in sc.quantities.iter().enumerate() {
            let (tq, bq) = (&thesis.quantities[i], &best.quantities[i]);
            if !q.commanded_deg.is_empty() {
                s += &format!("{:<26}", format!("{} commanded", q.label));
                q.commanded_deg.iter().for_each(|v| s += &cell(*v));
                s += "\n";
            }
            s += &format!("{:<26}", format!("{} true", q.label));
            bq.true_deg.iter().for_each(|v| s += &cell(*v));
            s += "\n";
            if !q.thesis_deg.is_empty() {
                s += &format!("{:<26}", format!("{} thesis (2011)", q.label));
                q.thesis_deg.iter().for_each(|v| s += &cell(*v));
                s += "\n";
            }
            s += &format!("{:<26}", format!("{} est. thesis", q.label));
            tq.est_deg.iter().for_each(|v| s += &cell(*v));
            s += "\n";
            s += &format!("{:<26}", format!("{} est. best", q.label));
            bq.est_deg.iter().for_each(|v| s += &cell(*v));
            s += "\n";
        }
        s += "\nRMSE / max error over the run (°):\n";
        for (i, q) in sc.quantities.iter().enumerate() {
            s += &format!(
                "  {:<22} thesis {:>7.3} / {:>7.3}   best {:>7.3} / {:>7.3}\n",
                q.label,
                thesis.quantities[i].rmse_deg,
                thesis.quantities[i].max_deg,
                best.quantities[i].rmse_deg,
                best.quantities[i].max_deg
            );
        }
        s += &format!(
            "  {:<22} thesis {:>7.3} / {:>7.3}   best {:>7.3} / {:>7.3}\n\n",
            "all", thesis.rmse_deg, thesis.max_deg, best.rmse_deg, best.max_deg
        );
    }
    if results.len() > 1 {
        s += "## Summary (°)\n\n";
        s += "RMSE / max over the whole run against the true trajectory; `at stamps` = largest error at\n";
        s += "the table's time stamps (the only comparison the thesis could make: its sensor-derived\n";
        s += "values against the commanded waypoints).\n\n";
        s += &format!(
            "{:<14} {:>18} {:>18} {:>10} {:>10} {:>12}\n",
            "scenario", "thesis rmse/max", "best rmse/max", "thesis@st", "best@st", "2011 @stamps"
        );
        for (sc, t, b) in results {
            let thesis_2011 = stamp_error(
                sc.quantities
                    .iter()
                    .map(|q| (&q.thesis_deg, &q.commanded_deg)),
            );
            let ours = |r: &EvalResult| {
                stamp_error(r.quantities.iter().map(|q| (&q.est_deg, &q.true_deg)))
            };
            s += &format!(
                "{:<14} {:>8.3} / {:>7.3} {:>8.3} / {:>7.3} {:>10.2} {:>10.2} {:>12}\n",
                t.scenario,
                t.rmse_deg,
                t.max_deg,
                b.rmse_deg,
                b.max_deg,
                ours(t),
                ours(b),
                if thesis_2011.is_finite() {
                    format!("{thesis_2011:.2}")
                } else {
                    "–".into()
                }
            );
        }
    }
    s
}
