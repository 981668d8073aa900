//! The paper's numbers (docs/model.md §7), for the report to put beside ours.

/// Success rates (%) in the paper's column order.
pub const ENVS: [&str; 4] = ["two-room", "reacher", "pusht", "cube"];

/// Main table rows: (row label, success per env in `ENVS` order).
pub const MAIN: [(&str, [f64; 4]); 5] = [
    ("PLDM", [97.0, 78.0, 78.0, 65.0]),
    ("DINO-WM", [100.0, 79.0, 74.0, 86.0]),
    ("LeWM", [87.0, 86.0, 96.0, 74.0]),
    ("Fast-LeWM", [98.0, 88.0, 96.0, 80.0]),
    ("Fast-LeWM + self-consistency", [98.0, 90.0, 98.0, 82.0]),
];

/// Ablation rows, same order.
pub const ABLATION: [(&str, [f64; 4]); 4] = [
    ("Long-Action LeWM", [76.0, 70.0, 80.0, 58.0]),
    ("terminal-only", [96.0, 80.0, 90.0, 72.0]),
    ("full", [98.0, 88.0, 96.0, 80.0]),
    ("no state token", [94.0, 82.0, 92.0, 80.0]),
];

/// Efficiency on Two-Room (RTX 4090, whole eval): (model, calls per candidate, dynamics s, CEM s).
pub const EFFICIENCY: [(&str, usize, f64, f64); 2] = [("LeWM", 5, 31.4, 54.4), ("Fast-LeWM", 1, 8.0, 28.3)];

/// The paper's figure for `row` on `env`, if it reports one.
pub fn lookup(table: &[(&str, [f64; 4])], row: &str, env: &str) -> Option<f64> {
    let col = ENVS.iter().position(|e| *e == env)?;
    table.iter().find(|(r, _)| *r == row).map(|(_, v)| v[col])
}
