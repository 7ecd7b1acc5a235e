//! Where `run`'s options come from, strongest first: the command line, `GYROBRIDGE_*`
//! environment variables (`--give-up-after` is `GYROBRIDGE_GIVE_UP_AFTER`), the `[run]`
//! table of a configuration file (`--config FILE`, else `./gyrobridge.toml` when it exists),
//! then the defaults. A key of the file is a `run` option's long name; a flag takes `true`
//! or `false`, an option given several times a list.
//!
//! ```toml
//! [run]
//! uart = "usb:A10K3XQZ@921600"
//! record = "/var/lib/gyrobridge/"
//! rotate-s = 3600
//! give-up-after = 600
//! max-loss = 0.001
//! quiet = true
//! ```

use anyhow::Context;
use clap::CommandFactory;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The configuration file `run` reads when `--config` is not given.
pub const DEFAULT_CONFIG: &str = "gyrobridge.toml";

/// What `run --help` and its manual page say of where options come from.
pub const SOURCES: &str = "Options also come from the environment, GYROBRIDGE_ and the long \
name in capitals (--give-up-after: GYROBRIDGE_GIVE_UP_AFTER), and from the [run] table of \
./gyrobridge.toml or --config FILE (give-up-after = 600); the command line wins, then the \
environment, then the file.";

/// The environment variable of `run` option `--long`: `GYROBRIDGE_` and the name in capitals
/// with `_` for `-`.
pub fn env_name(long: &str) -> String {
    format!("GYROBRIDGE_{}", long.to_uppercase().replace('-', "_"))
}

/// The whole command line interface, every `run` option also read from its environment
/// variable (see [`env_name`]).
pub fn command() -> clap::Command {
    super::Cli::command().mut_subcommand("run", |run| {
        run.after_help(SOURCES).mut_args(|a| match a.get_long() {
            Some(long) if long != "help" && long != "config" => {
                let var = env_name(long);
                a.env(var)
            }
            _ => a,
        })
    })
}

/// The options a configuration file gave: the arguments they stand for, and the keys.
#[derive(Debug, Default)]
pub struct FromFile {
    /// The file read, if any.
    pub path: Option<PathBuf>,
    /// The keys taken from it, in the file's order.
    pub keys: Vec<String>,
    /// The keys the command line or the environment overrode.
    pub overridden: Vec<String>,
}

/// Whether `args` (after the subcommand) name `--long` (as `--long`, `--long=V`).
fn given(args: &[OsString], long: &str) -> bool {
    let flag = format!("--{long}");
    let with = format!("--{long}=");
    args.iter().any(|a| {
        a.to_str()
            .is_some_and(|a| a == flag || a.starts_with(&with))
    })
}

/// The value of `--config` among `args`.
fn config_arg(args: &[OsString]) -> Option<PathBuf> {
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let s = a.to_string_lossy();
        if s == "--config" {
            return it.next().map(PathBuf::from);
        }
        if let Some(v) = s.strip_prefix("--config=") {
            return Some(PathBuf::from(v));
        }
    }
    None
}

/// `argv` with the options of `run`'s configuration file inserted right after `run`, those
/// the command line or the environment give left out; errors name the file, line and key.
/// Other subcommands are left as they are.
pub fn expand(argv: Vec<OsString>) -> anyhow::Result<(Vec<OsString>, FromFile)> {
    let mut from = FromFile::default();
    if argv.get(1).and_then(|a| a.to_str()) != Some("run") {
        return Ok((argv, from));
    }
    let user = &argv[2..];
    let path = match config_arg(user) {
        Some(p) => p,
        None if Path::new(DEFAULT_CONFIG).is_file() => PathBuf::from(DEFAULT_CONFIG),
        None => return Ok((argv, from)),
    };
    let text = crate::input::config_text(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let p = path.display();
    let doc: toml::Spanned<toml::Table> = toml::from_str(&text).map_err(|e| {
        let line = e
            .span()
            .map_or(1, |s| crate::input::line_of(&text, s.start));
        anyhow::anyhow!("{p}:{line}: {}", e.message().trim())
    })?;
    let line_of_key = |key: &str| {
        text.lines()
            .position(|l| {
                l.trim_start()
                    .strip_prefix(key)
                    .is_some_and(|r| r.trim_start().starts_with('='))
            })
            .map_or(1, |i| i + 1)
    };
    let doc = doc.into_inner();
    if let Some(k) = doc.keys().find(|k| *k != "run") {
        anyhow::bail!(
            "{p}:{}: `{k}`: only a [run] table is read (run's options)",
            line_of_key(k)
        );
    }
    let Some(run) = doc.get("run") else {
        return Ok((argv, from));
    };
    let table = run
        .as_table()
        .with_context(|| format!("{p}: `run` must be a table ([run])"))?;
    let cmd = command();
    let run_cmd = cmd.find_subcommand("run").expect("run is a subcommand");
    let links = ["uart", "slcan", "can"];
    let link_elsewhere = links
        .iter()
        .any(|l| given(user, l) || std::env::var_os(env_name(l)).is_some());
    let mut extra: Vec<OsString> = Vec::new();
    for (key, value) in table {
        let line = line_of_key(key);
        let Some(arg) = run_cmd
            .get_arguments()
            .find(|a| a.get_long() == Some(key.as_str()) && key != "config" && key != "help")
        else {
            anyhow::bail!(
                "{p}:{line}: `{key}` is not a run option (keys are run's long option names: give-up-after, record, ...)"
            );
        };
        let outranked = given(user, key)
            || std::env::var_os(env_name(key)).is_some()
            || (links.contains(&key.as_str()) && link_elsewhere);
        if outranked {
            from.overridden.push(key.clone());
            continue;
        }
        let flag = matches!(
            arg.get_action(),
            clap::ArgAction::SetTrue | clap::ArgAction::SetFalse
        );
        let scalar = |v: &toml::Value| -> anyhow::Result<String> {
            Ok(match v {
                toml::Value::String(s) => s.clone(),
                toml::Value::Integer(i) => i.to_string(),
                toml::Value::Float(f) => f.to_string(),
                toml::Value::Boolean(b) => b.to_string(),
                _ => anyhow::bail!("{p}:{line}: `{key}`: want a string, number or boolean"),
            })
        };
        match value {
            toml::Value::Boolean(on) if flag => {
                if *on {
                    extra.push(format!("--{key}").into());
                }
            }
            _ if flag => anyhow::bail!("{p}:{line}: `{key}` is a flag: true or false"),
            toml::Value::Array(items) => {
                for v in items {
                    extra.push(format!("--{key}").into());
                    extra.push(scalar(v)?.into());
                }
            }
            v => {
                extra.push(format!("--{key}").into());
                extra.push(scalar(v)?.into());
            }
        }
        from.keys.push(key.clone());
    }
    from.path = Some(path);
    let mut out = argv[..2].to_vec();
    out.extend(extra);
    out.extend_from_slice(user);
    Ok((out, from))
}
