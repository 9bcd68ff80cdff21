//! The multi-method table, as text for the terminal or as Markdown, LaTeX or CSV for papers:
//! AUROC, FPR@95, AP, range-binned AP, PQ/UQ and mIoU with the paper's two decimals; in
//! Markdown and LaTeX the best value of each column is bold (lowest for FPR@95).

use std::fmt::Write as _;

use super::Report;

/// How `score` prints its table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TableFormat {
    Text,
    Markdown,
    Latex,
    Csv,
}

pub fn table(r: &Report, format: TableFormat) -> String {
    match format {
        TableFormat::Text => text(r),
        _ => paper(r, format),
    }
}

/// One column of the paper table: its title, and per method its value (None: not available).
struct Column {
    title: &'static str,
    values: Vec<Option<f64>>,
    lower_is_better: bool,
}

fn columns(r: &Report) -> Vec<Column> {
    let col = |title, lower_is_better, f: &dyn Fn(&super::MethodResult) -> Option<f64>| Column {
        title,
        values: r.methods.iter().map(f).collect(),
        lower_is_better,
    };
    let mut cols = vec![
        col("AUROC", false, &|m| m.point.auroc),
        col("FPR@95", true, &|m| m.point.fpr95),
        col("AP", false, &|m| m.point.ap),
    ];
    const BINS: [&str; 5] = [
        "AP 2.5-10 m",
        "AP 10-20 m",
        "AP 20-30 m",
        "AP 30-40 m",
        "AP 40-50 m",
    ];
    for (b, title) in BINS.iter().enumerate() {
        cols.push(col(title, false, &move |m| {
            m.range_ap.get(b).and_then(|x| x.ap)
        }));
    }
    if r.methods.iter().any(|m| m.object.is_some()) {
        cols.push(col("PQ", false, &|m| m.object.map(|o| o.pq)));
        cols.push(col("UQ", false, &|m| m.object.map(|o| o.uq)));
    }
    if r.methods.iter().any(|m| m.semantic.is_some()) {
        cols.push(col("mIoU", false, &|m| m.semantic.as_ref().map(|s| s.miou)));
    }
    cols
}

/// The best value of a column, compared as printed (two decimals), so ties are all bold.
fn best(c: &Column) -> Option<String> {
    let shown: Vec<(f64, String)> = c
        .values
        .iter()
        .flatten()
        .map(|v| (*v, format!("{v:.2}")))
        .collect();
    let pick = if c.lower_is_better {
        shown.iter().min_by(|a, b| a.0.total_cmp(&b.0))
    } else {
        shown.iter().max_by(|a, b| a.0.total_cmp(&b.0))
    };
    pick.map(|(_, s)| s.clone())
}

fn latex_escape(s: &str) -> String {
    s.chars()
        .flat_map(|c| match c {
            '_' | '%' | '&' | '#' | '$' | '{' | '}' => vec!['\\', c],
            _ => vec![c],
        })
        .collect()
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn paper(r: &Report, format: TableFormat) -> String {
    let cols = columns(r);
    let bests: Vec<Option<String>> = cols.iter().map(best).collect();
    let cell = |c: usize, m: usize| -> String {
        let Some(v) = cols[c].values[m] else {
            return match format {
                TableFormat::Csv => String::new(),
                _ => "-".into(),
            };
        };
        let s = format!("{v:.2}");
        let bold = bests[c].as_deref() == Some(s.as_str()) && r.methods.len() > 1;
        match (format, bold) {
            (TableFormat::Markdown, true) => format!("**{s}**"),
            (TableFormat::Latex, true) => format!("\\textbf{{{s}}}"),
            _ => s,
        }
    };
    let mut out = String::new();
    match format {
        TableFormat::Markdown => {
            let titles: Vec<&str> = cols.iter().map(|c| c.title).collect();
            let _ = writeln!(out, "| method | {} |", titles.join(" | "));
            let _ = writeln!(out, "|---|{}", "---:|".repeat(cols.len()));
            for (m, method) in r.methods.iter().enumerate() {
                let cells: Vec<String> = (0..cols.len()).map(|c| cell(c, m)).collect();
                let _ = writeln!(
                    out,
                    "| {} | {} |",
                    method.name.replace('|', "\\|"),
                    cells.join(" | ")
                );
            }
        }
        TableFormat::Latex => {
            let _ = writeln!(out, "\\begin{{tabular}}{{l{}}}", "r".repeat(cols.len()));
            let _ = writeln!(out, "\\toprule");
            let titles: Vec<String> = cols.iter().map(|c| latex_escape(c.title)).collect();
            let _ = writeln!(out, "Method & {} \\\\", titles.join(" & "));
            let _ = writeln!(out, "\\midrule");
            for (m, method) in r.methods.iter().enumerate() {
                let cells: Vec<String> = (0..cols.len()).map(|c| cell(c, m)).collect();
                let _ = writeln!(
                    out,
                    "{} & {} \\\\",
                    latex_escape(&method.name),
                    cells.join(" & ")
                );
            }
            let _ = writeln!(out, "\\bottomrule");
            let _ = writeln!(out, "\\end{{tabular}}");
        }
        _ => {
            let titles: Vec<String> = cols.iter().map(|c| csv_field(c.title)).collect();
            let _ = writeln!(out, "method,{}", titles.join(","));
            for (m, method) in r.methods.iter().enumerate() {
                let cells: Vec<String> = (0..cols.len()).map(|c| cell(c, m)).collect();
                let _ = writeln!(out, "{},{}", csv_field(&method.name), cells.join(","));
            }
        }
    }
    out
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.2}"))
}

/// The terminal table: one row per method, then object-level and semantic details.
fn text(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} scans, anomaly label {}, protocol {:?}",
        r.scans, r.anomaly_label, r.protocol
    );
    let w = r
        .methods
        .iter()
        .map(|m| m.name.len())
        .max()
        .unwrap_or(6)
        .max(6);
    let _ = writeln!(s, "{:<w$}  {:>7} {:>7} {:>7} {:>10}   AP by range (m): 2.5-10 10-20 20-30 30-40 40-50   scans", "method", "AUROC", "FPR95", "AP", "threshold");
    for m in &r.methods {
        let bins: Vec<String> = m
            .range_ap
            .iter()
            .map(|b| format!("{:>6}", fmt(b.ap)))
            .collect();
        let thr = m.point.threshold.map_or("-".into(), |t| format!("{t:.4}"));
        let _ = writeln!(
            s,
            "{:<w$}  {:>7} {:>7} {:>7} {:>10}   {:>16}{}   {}",
            m.name,
            fmt(m.point.auroc),
            fmt(m.point.fpr95),
            fmt(m.point.ap),
            thr,
            "",
            bins.join(" "),
            m.scans_scored
        );
    }
    if r.methods.iter().any(|m| m.object.is_some()) {
        let _ = writeln!(
            s,
            "\n{:<w$}  {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>6} {:>6}",
            "method", "RecallQ", "SQ", "RQ", "UQ", "PQ", "TP", "FP", "FN"
        );
        for m in &r.methods {
            if let Some(o) = &m.object {
                let _ = writeln!(
                    s,
                    "{:<w$}  {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>6} {:>6} {:>6}",
                    m.name, o.recall_q, o.sq, o.rq, o.uq, o.pq, o.tp, o.fp, o.fn_
                );
            }
        }
    }
    for m in &r.methods {
        if let Some(sem) = &m.semantic {
            let _ = writeln!(s, "\n{}: mIoU {:.2}", m.name, sem.miou);
            for (c, v) in &sem.per_class {
                let _ = writeln!(s, "  {c:<22} {v:>6.2}");
            }
        }
    }
    s
}
