//! `tender cluster up|status|down`: one command that starts a world-server and one agent process per role,
//! supervises them (reaps every child, restarts agents that died), and stops them all.
//!
//! The supervisor keeps a status file `<temp>/tender-clusters/<name>.json` (written atomically) that
//! `status` reads and `down` uses to signal the supervisor.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde_json::json;

#[derive(clap::Args)]
pub struct UpArgs {
    /// Cluster name.
    #[arg(long)]
    name: String,
    /// Test-case name or scenario TOML path.
    #[arg(long, default_value = "star")]
    scenario: String,
    /// The agent processes' planner.
    #[command(flatten)]
    planner: crate::planners::PlannerArgs,
    /// Worlds per batch.
    #[arg(long, default_value_t = 1)]
    worlds: usize,
    /// Episodes before the cluster stops by itself.
    #[arg(long, default_value_t = 1)]
    episodes: u64,
    /// Action deadline, milliseconds.
    #[arg(long, default_value_t = 5.0)]
    action_timeout: f64,
    /// Also record world 0 with `tender record` into this MCAP file.
    #[arg(long)]
    record: Option<PathBuf>,
    /// The world-server steps its batch as two halves in a pipeline (`tender world-server --pipeline`).
    #[arg(long)]
    pipeline: bool,
    /// The agent processes: a worker and a station agent (`roles`), or one for the whole team (`team`).
    #[arg(long, value_enum, default_value_t = super::AgentLayout::Roles)]
    agents: super::AgentLayout,
    /// How the world-server and the agents wait for each other (`event`, `waitset` or `spin:US`;
    /// docs/runtime.md).
    #[arg(long, default_value_t = tender_runtime::WakeUp::default())]
    wake_up: tender_runtime::WakeUp,
}

#[derive(clap::Args)]
pub struct NameArgs {
    /// Cluster name.
    #[arg(long)]
    name: String,
}

#[derive(clap::Args)]
pub struct StatusArgs {
    /// Cluster name.
    #[arg(long)]
    name: String,
    /// Print the status as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Where a cluster's status file lives.
pub(crate) fn status_path(name: &str) -> PathBuf {
    std::env::temp_dir()
        .join("tender-clusters")
        .join(format!("{name}.json"))
}

struct Member {
    role: &'static str,
    args: Vec<String>,
    child: Child,
    restarts: u32,
}

fn spawn(args: &[String]) -> Result<Child> {
    let exe = std::env::current_exe()?;
    Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::inherit())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting a cluster process")
}

fn write_status(name: &str, members: &[Member], state: &str) -> Result<()> {
    let path = status_path(name);
    std::fs::create_dir_all(path.parent().expect("has a parent"))?;
    let value = json!({
        "cluster": name,
        "state": state,
        "supervisor_pid": std::process::id(),
        "processes": members.iter().map(|m| json!({
            "role": m.role, "pid": m.child.id(), "restarts": m.restarts,
        })).collect::<Vec<_>>(),
    });
    crate::write_atomically(&path, serde_json::to_string_pretty(&value)?.as_bytes())
}

pub fn up(args: UpArgs) -> Result<()> {
    tender_runtime::check_cluster_name(&args.name)?;
    let scenario = tender_world::Scenario::load(&args.scenario)?;
    args.planner.make(&scenario)?;
    // Agents resolve `learned` without --checkpoint to the shipped policy themselves (the same rule).
    let checkpoint = args.planner.checkpoint.clone();
    if let Ok(text) = std::fs::read_to_string(status_path(&args.name))
        && let Ok(value) = serde_json::from_str::<serde_json::Value>(&text)
        && value["state"] == "running"
        && value["supervisor_pid"]
            .as_u64()
            .is_some_and(|pid| alive(pid as u32))
    {
        bail!(
            "cluster `{}` is already running (supervisor pid {})",
            args.name,
            value["supervisor_pid"]
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing the signal handler")?;
    }
    let s = |v: &str| v.to_string();
    let mut members = Vec::new();
    let mut server_args = vec![
        s("world-server"),
        s("--cluster"),
        args.name.clone(),
        s("--scenario"),
        args.scenario.clone(),
        s("--worlds"),
        args.worlds.to_string(),
        s("--episodes"),
        args.episodes.to_string(),
        s("--action-timeout"),
        args.action_timeout.to_string(),
        s("--wake-up"),
        args.wake_up.to_string(),
    ];
    if args.pipeline {
        server_args.push(s("--pipeline"));
    }
    members.push(Member {
        role: "world-server",
        child: spawn(&server_args)?,
        args: server_args,
        restarts: 0,
    });
    if let Some(path) = &args.record {
        let record_args = vec![
            s("record"),
            s("--cluster"),
            args.name.clone(),
            s("--out"),
            path.display().to_string(),
        ];
        members.push(Member {
            role: "recorder",
            child: spawn(&record_args)?,
            args: record_args,
            restarts: 0,
        });
    }
    for &(role, name) in args.agents.processes() {
        let mut agent_args = vec![
            s("agent"),
            s("--role"),
            s(role),
            s("--planner"),
            args.planner.planner.clone(),
            s("--cluster"),
            args.name.clone(),
            s("--idle-exit"),
            s("30"),
            s("--wake-up"),
            args.wake_up.to_string(),
        ];
        if let Some(path) = &checkpoint {
            agent_args.push(s("--checkpoint"));
            agent_args.push(path.display().to_string());
        }
        members.push(Member {
            role: name,
            child: spawn(&agent_args)?,
            args: agent_args,
            restarts: 0,
        });
    }
    write_status(&args.name, &members, "running")?;
    eprintln!(
        "cluster {}: up ({} processes); `tender cluster status --name {}`",
        args.name,
        members.len(),
        args.name
    );
    let mut outcome = Ok(());
    'supervise: loop {
        if stop.load(Ordering::SeqCst) {
            break;
        }
        for i in 0..members.len() {
            let Some(status) = members[i].child.try_wait()? else {
                continue;
            };
            match members[i].role {
                "world-server" => {
                    if !status.success() {
                        outcome = Err(anyhow::anyhow!(
                            "cluster {}: the world-server failed ({status})",
                            args.name
                        ));
                    }
                    break 'supervise;
                }
                "recorder" => {}
                _ => {
                    // An agent died (killed, crashed): start another one; the world goes on meanwhile.
                    eprintln!(
                        "cluster {}: {} exited ({status}); restarting it",
                        args.name, members[i].role
                    );
                    members[i].child = spawn(&members[i].args)?;
                    members[i].restarts += 1;
                    write_status(&args.name, &members, "running")?;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    // Stop: agents leave on the server's shutdown by themselves; give them a moment, then end the rest.
    let deadline = Instant::now() + Duration::from_secs(5);
    for m in &mut members {
        if m.role == "world-server" && stop.load(Ordering::SeqCst) {
            let _ = m.child.kill();
        }
    }
    for m in &mut members {
        while m.child.try_wait()?.is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        if m.child.try_wait()?.is_none() {
            let _ = m.child.kill();
        }
        let _ = m.child.wait();
    }
    write_status(&args.name, &members, "stopped")?;
    eprintln!("cluster {}: down", args.name);
    outcome
}

/// Whether `pid` is a live process (a zombie, exited but not yet reaped by its parent, is not).
fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state is the first field after the parenthesised command name.
        Ok(stat) => stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| !rest.trim_start().starts_with(['Z', 'X'])),
        Err(_) => false,
    }
}

pub fn status(args: StatusArgs) -> Result<()> {
    let path = status_path(&args.name);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cluster `{}`: no status file {}", args.name, path.display()))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a cluster status file", path.display()))?;
    let supervisor = value["supervisor_pid"].as_u64().unwrap_or(0) as u32;
    let state = if value["state"] == "running" && !alive(supervisor) {
        "dead (supervisor gone)"
    } else {
        value["state"].as_str().unwrap_or("?")
    };
    let processes: Vec<serde_json::Value> = value["processes"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|p| {
            let pid = p["pid"].as_u64().unwrap_or(0) as u32;
            let mut row = json!({
                "role": p["role"].as_str().unwrap_or("?"),
                "pid": pid,
                "alive": alive(pid),
                "restarts": p["restarts"],
            });
            // A training cluster's learner also reports chunks, weights versions and lag.
            for key in ["chunks", "weights_version", "lag"] {
                if !p[key].is_null() {
                    row[key] = p[key].clone();
                }
            }
            row
        })
        .collect();
    if args.json {
        let summary = json!({
            "cluster": args.name,
            "state": state,
            "supervisor_pid": supervisor,
            "processes": processes,
        });
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    println!(
        "cluster {}: {state} (supervisor pid {supervisor})",
        args.name
    );
    let training = processes.iter().any(|p| !p["chunks"].is_null());
    if training {
        println!("| process | pid | alive | restarts | chunks | weights version | lag |");
        println!("|---|---|---|---|---|---|---|");
    } else {
        println!("| process | pid | alive | restarts |");
        println!("|---|---|---|---|");
    }
    let cell = |v: &serde_json::Value| {
        if v.is_null() {
            "-".to_string()
        } else {
            v.to_string()
        }
    };
    for p in &processes {
        let mut line = format!(
            "| {} | {} | {} | {} |",
            p["role"].as_str().unwrap_or("?"),
            p["pid"],
            if p["alive"] == true { "yes" } else { "no" },
            cell(&p["restarts"])
        );
        if training {
            line += &format!(
                " {} | {} | {} |",
                cell(&p["chunks"]),
                cell(&p["weights_version"]),
                cell(&p["lag"])
            );
        }
        println!("{line}");
    }
    Ok(())
}

pub fn down(args: NameArgs) -> Result<()> {
    let path = status_path(&args.name);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cluster `{}`: no status file {}", args.name, path.display()))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a cluster status file", path.display()))?;
    let supervisor = value["supervisor_pid"]
        .as_u64()
        .context("no supervisor pid")? as u32;
    if !alive(supervisor) {
        println!("cluster {}: not running", args.name);
        return Ok(());
    }
    let status = Command::new("kill")
        .args(["-TERM", &supervisor.to_string()])
        .status()?;
    if !status.success() {
        bail!(
            "cluster {}: could not signal the supervisor (pid {supervisor})",
            args.name
        );
    }
    let deadline = Instant::now() + Duration::from_secs(15);
    while alive(supervisor) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    if alive(supervisor) {
        bail!(
            "cluster {}: the supervisor (pid {supervisor}) did not stop within 15 s",
            args.name
        );
    }
    println!("cluster {}: down", args.name);
    Ok(())
}
