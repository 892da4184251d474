//! `tender bench ...`: throughput figures, one module per benchmark. Each prints markdown tables, or with
//! `--json` one JSON object (see [`Report`]). Compare figures as ratios from one run (the machine is shared
//! and noisy).

pub mod ipc;
pub mod nn;
pub mod plan;
pub mod planners;
pub mod rollout;
pub mod world;

use serde_json::{Map, Value};

/// One column of a benchmark table: its JSON key, its heading and the decimals of its numbers.
pub struct Column {
    pub key: &'static str,
    pub heading: &'static str,
    pub decimals: usize,
}

pub const fn column(key: &'static str, heading: &'static str, decimals: usize) -> Column {
    Column {
        key,
        heading,
        decimals,
    }
}

/// A benchmark's output, written once for both readers: markdown tables as the rows come (so long runs show
/// progress), or with `json` nothing until [`Report::finish`] prints `{"title": ..., "tables": {name: [row
/// objects keyed by column]}}`.
pub struct Report {
    json: bool,
    title: String,
    tables: Map<String, Value>,
    current: Option<(String, &'static [Column])>,
}

impl Report {
    pub fn new(json: bool, title: impl Into<String>) -> Report {
        let title = title.into();
        if !json {
            println!("{title}");
        }
        Report {
            json,
            title,
            tables: Map::new(),
            current: None,
        }
    }

    /// Starts the table `name` (a JSON key; `caption`, if any, is printed above the markdown table).
    pub fn table(&mut self, name: &str, caption: Option<&str>, columns: &'static [Column]) {
        if !self.json {
            println!();
            if let Some(caption) = caption {
                println!("{caption}");
                println!();
            }
            let headings: Vec<&str> = columns.iter().map(|c| c.heading).collect();
            println!("| {} |", headings.join(" | "));
            println!("|{}", "---|".repeat(columns.len()));
        }
        self.tables
            .insert(name.to_string(), Value::Array(Vec::new()));
        self.current = Some((name.to_string(), columns));
    }

    /// One row of the current table, a value per column (numbers, strings; null prints as `-`).
    pub fn row(&mut self, values: &[Value]) {
        let (name, columns) = self.current.as_ref().expect("a table first");
        assert_eq!(values.len(), columns.len(), "one value per column");
        if self.json {
            let row: Map<String, Value> = columns
                .iter()
                .zip(values)
                .map(|(c, v)| (c.key.to_string(), v.clone()))
                .collect();
            if let Some(Value::Array(rows)) = self.tables.get_mut(name) {
                rows.push(Value::Object(row));
            }
        } else {
            let cells: Vec<String> = columns
                .iter()
                .zip(values)
                .map(|(c, v)| match v {
                    Value::Number(n) if n.is_f64() => {
                        format!("{:.*}", c.decimals, n.as_f64().unwrap_or(f64::NAN))
                    }
                    Value::String(s) => s.clone(),
                    Value::Null => "-".to_string(),
                    other => other.to_string(),
                })
                .collect();
            println!("| {} |", cells.join(" | "));
        }
    }

    /// Prints the JSON object (with `--json`); the markdown was printed as it came.
    pub fn finish(self) -> anyhow::Result<()> {
        if self.json {
            let value = serde_json::json!({ "title": self.title, "tables": self.tables });
            println!("{}", serde_json::to_string_pretty(&value)?);
        }
        Ok(())
    }
}

/// CPU time (user + system) so far, in seconds, of `who`: `libc::RUSAGE_SELF` (this process, every
/// thread) or `libc::RUSAGE_CHILDREN` (its waited-for children).
pub(crate) fn cpu_seconds(who: libc::c_int) -> f64 {
    // SAFETY: `getrusage` writes one `rusage` struct into the zeroed one we own; no other memory is touched.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        libc::getrusage(who, &mut usage);
        usage
    };
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    seconds(usage.ru_utime) + seconds(usage.ru_stime)
}
