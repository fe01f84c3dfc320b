//! A throw-away PostgreSQL cluster from the system's packages, on a free
//! loopback port, for the fleet tests.
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::free_port;

/// A PostgreSQL cluster in a temporary directory, run as the `postgres` user
/// when the tests run as root (initdb refuses root). Stopped on drop.
pub struct PgHarness {
    bin: PathBuf,
    dir: tempfile::TempDir,
    port: u16,
    as_postgres: bool,
    tls: bool,
}

/// TLS of a test cluster: `ssl = on` with this certificate and key (PEM),
/// and `pg_hba.conf` refusing every TCP connection that is not TLS.
pub struct PgTls {
    /// Server certificate (PEM).
    pub cert: String,
    /// Server private key (PEM).
    pub key: String,
}

fn pg_bin_dir() -> Option<PathBuf> {
    if let Ok(d) = std::env::var("LFD_PG_BIN") {
        let d = PathBuf::from(d);
        return d.join("initdb").exists().then_some(d);
    }
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .ok()?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let v: u32 = e.file_name().to_str()?.parse().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").exists().then_some((v, bin))
        })
        .collect();
    found.sort();
    found.pop().map(|(_, b)| b)
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

impl PgHarness {
    /// initdb + start, or None (with the skip line printed) when PostgreSQL
    /// is not installed.
    pub fn start() -> Option<Self> {
        Self::start_with(None)
    }

    /// [`PgHarness::start`], serving TLS only when `tls` is given.
    pub fn start_with(tls: Option<PgTls>) -> Option<Self> {
        let Some(bin) = pg_bin_dir() else {
            println!("skipped: postgres not installed");
            return None;
        };
        let as_postgres = is_root();
        let dir = tempfile::Builder::new()
            .prefix("lfd-pg-")
            .tempdir()
            .unwrap();
        if as_postgres {
            let st = Command::new("chown")
                .args(["postgres:", dir.path().to_str().unwrap()])
                .status()
                .unwrap();
            assert!(
                st.success(),
                "chown of the PostgreSQL test directory failed"
            );
        }
        let h = Self {
            bin,
            dir,
            port: free_port(),
            as_postgres,
            tls: tls.is_some(),
        };
        let data = h.data();
        h.run(
            "initdb",
            &[
                "-D",
                data.to_str().unwrap(),
                "-A",
                "trust",
                "-U",
                "postgres",
                "-E",
                "UTF8",
                "--locale=C",
                "--no-sync",
            ],
        );
        if let Some(t) = &tls {
            h.write_owned("server.crt", &t.cert, 0o644);
            h.write_owned("server.key", &t.key, 0o600);
            h.write_owned(
                "data/pg_hba.conf",
                "local all all trust\nhostssl all all 127.0.0.1/32 trust\nhostnossl all all 127.0.0.1/32 reject\n",
                0o600,
            );
        }
        h.start_server();
        Some(h)
    }

    /// Writes `text` to `name` in the cluster directory, owned by the
    /// server's user, with `mode`.
    pub fn write_owned(&self, name: &str, text: &str, mode: u32) {
        use std::os::unix::fs::PermissionsExt;
        let p = self.dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        if self.as_postgres {
            let st = Command::new("chown")
                .args(["postgres:", p.to_str().unwrap()])
                .status()
                .unwrap();
            assert!(st.success(), "chown {name} failed");
        }
    }

    fn data(&self) -> PathBuf {
        self.dir.path().join("data")
    }

    /// Runs one of the cluster's tools (as `postgres` when the tests run as
    /// root) in the cluster directory; panics with its output on failure.
    pub fn run(&self, tool: &str, args: &[&str]) -> std::process::Output {
        let exe = self.bin.join(tool);
        let mut cmd = if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(&exe);
            c
        } else {
            Command::new(&exe)
        };
        cmd.args(args).current_dir(self.dir.path());
        let out = cmd
            .output()
            .unwrap_or_else(|e| panic!("cannot run {tool}: {e}"));
        if !out.status.success() {
            let log = std::fs::read_to_string(self.dir.path().join("log")).unwrap_or_default();
            panic!(
                "{tool} {args:?} failed: {}\n{}\nserver log:\n{log}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        out
    }

    fn start_server(&self) {
        let mut opts = format!(
            "-c listen_addresses=127.0.0.1 -p {} -c unix_socket_directories={} -c max_connections=100",
            self.port,
            self.dir.path().display()
        );
        if self.tls {
            let d = self.dir.path();
            opts.push_str(&format!(
                " -c ssl=on -c ssl_cert_file={} -c ssl_key_file={}",
                d.join("server.crt").display(),
                d.join("server.key").display()
            ));
        }
        let data = self.data();
        let log = self.dir.path().join("log");
        self.run(
            "pg_ctl",
            &[
                "-D",
                data.to_str().unwrap(),
                "-l",
                log.to_str().unwrap(),
                "-o",
                &opts,
                "-w",
                "-t",
                "60",
                "start",
            ],
        );
    }

    /// Kills the server the hard way (`pg_ctl stop -m immediate`: no
    /// checkpoint, crash recovery on the next start).
    pub fn kill(&self) {
        let data = self.data();
        self.run(
            "pg_ctl",
            &[
                "-D",
                data.to_str().unwrap(),
                "-m",
                "immediate",
                "-w",
                "stop",
            ],
        );
    }

    /// Starts the server again on the same port.
    pub fn restart(&self) {
        self.start_server();
    }

    /// `postgres://postgres@127.0.0.1:PORT/postgres`.
    pub fn url(&self) -> String {
        format!("postgres://postgres@127.0.0.1:{}/postgres", self.port)
    }

    /// The loopback port.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Directory of the cluster (data, log).
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }
}

impl Drop for PgHarness {
    fn drop(&mut self) {
        let data = self.data();
        let exe = self.bin.join("pg_ctl");
        let mut cmd = if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(&exe);
            c
        } else {
            Command::new(&exe)
        };
        let _ = cmd
            .args([
                "-D",
                data.to_str().unwrap(),
                "-m",
                "immediate",
                "-w",
                "stop",
            ])
            .output();
    }
}
