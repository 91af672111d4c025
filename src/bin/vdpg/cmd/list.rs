//! `vdpg cases` and `vdpg printers`: what is built in.

use crate::exit::{Code, Failure, EXIT_FAILURE};
use anyhow::Context;
use vdpg::cases;
use vdpg::printer::{self, PrinterProfile};

/// `vdpg cases`: the built-in cases, one a line.
pub(crate) fn cases() -> Result<(), Failure> {
    for name in cases::CASE_NAMES {
        println!("{name}");
    }
    Ok(())
}

/// `vdpg printers`: the built-in printer profiles, the default marked.
pub(crate) fn printers() -> Result<(), Failure> {
    for (name, _) in printer::BUILTIN_PRINTERS {
        let p = PrinterProfile::builtin(name)
            .with_context(|| format!("built-in profile {name}"))
            .code(EXIT_FAILURE)?;
        let default = if name == printer::DEFAULT_PRINTER {
            " (default)"
        } else {
            ""
        };
        println!("{name}{default}: {}", p.name);
    }
    Ok(())
}
