//! `lfd completions SHELL` and `lfd man`: shell completions (`clap_complete`)
//! and man pages (`clap_mangen`), generated from the same command definition
//! as the parser, so that they list exactly the commands and flags `lfd` has.
use anyhow::{Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes the completion script of `shell` for `cmd` to `out`; a reader
/// that stops early (`| head`) is not an error.
pub fn completions(
    cmd: &mut clap::Command,
    shell: clap_complete::Shell,
    out: &mut dyn Write,
) -> Result<()> {
    let name = cmd.get_name().to_string();
    let mut buf = Vec::new();
    clap_complete::generate(shell, cmd, name, &mut buf);
    write_all(out, &buf)
}

fn write_all(out: &mut dyn Write, bytes: &[u8]) -> Result<()> {
    match out.write_all(bytes).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(e).context("cannot write to stdout")
        }
        _ => Ok(()),
    }
}

/// Without `dir`: the top page (`lfd.1`) on `out`. With `dir`: one page per
/// command and subcommand (`lfd.1`, `lfd-skill-create.1`, ...) written there;
/// returns the files written.
pub fn man(cmd: clap::Command, dir: Option<&Path>, out: &mut dyn Write) -> Result<Vec<PathBuf>> {
    let Some(dir) = dir else {
        let mut buf = Vec::new();
        clap_mangen::Man::new(cmd)
            .render(&mut buf)
            .context("cannot render the man page")?;
        write_all(out, &buf)?;
        return Ok(vec![]);
    };
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create the directory", dir.display()))?;
    clap_mangen::generate_to(cmd, dir)
        .with_context(|| format!("{}: cannot write the man pages", dir.display()))?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "1"))
        .collect();
    files.sort();
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd() -> clap::Command {
        clap::Command::new("lfd")
            .about("test")
            .subcommand(clap::Command::new("reproduce").arg(clap::arg!(--"tool-radius" <R>)))
    }

    #[test]
    fn completions_name_the_subcommands_and_flags() {
        for shell in [
            clap_complete::Shell::Bash,
            clap_complete::Shell::Zsh,
            clap_complete::Shell::Fish,
        ] {
            let mut out = Vec::new();
            completions(&mut cmd(), shell, &mut out).unwrap();
            let text = String::from_utf8(out).unwrap();
            assert!(
                text.contains("reproduce") && text.contains("tool-radius"),
                "{shell}: {text}"
            );
        }
    }

    #[test]
    fn man_pages_one_per_command() {
        let mut top = Vec::new();
        man(cmd(), None, &mut top).unwrap();
        assert!(String::from_utf8(top).unwrap().starts_with(".ie"));
        let dir = tempfile::tempdir().unwrap();
        let files = man(cmd(), Some(dir.path()), &mut Vec::new()).unwrap();
        let names: Vec<_> = files
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["lfd-reproduce.1", "lfd.1"]);
    }
}
