//! `homearm up / down / status`.

use super::*;

#[derive(Args)]
pub struct Up {
    #[command(flatten)]
    system: SystemArg,
    /// Run the supervisor in the background and return once every service is alive.
    #[arg(long)]
    detach: bool,
    /// With --detach: how long to wait for every service to be alive, ms.
    #[arg(long, default_value_t = 15000)]
    wait_ms: u64,
    #[arg(long)]
    json: bool,
}

impl Up {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            system,
            detach,
            wait_ms,
            json,
        } = self;
        let sys = system.load(cfg)?;
        if detach {
            let report = lifecycle::up_detached(&sys, std::time::Duration::from_millis(wait_ms))?;
            print_report(&report, json);
        } else {
            lifecycle::up_foreground(sys)?;
        }
        Ok(())
    }
}

#[derive(Args)]
pub struct Down {
    #[command(flatten)]
    system: SystemArg,
    /// How long the supervisor may take to stop before it is killed, ms.
    #[arg(long, default_value_t = 10000)]
    timeout_ms: u64,
    #[arg(long)]
    json: bool,
}

impl Down {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self {
            system,
            timeout_ms,
            json,
        } = self;
        let sys = system.load(cfg)?;
        let report = lifecycle::down(&sys, std::time::Duration::from_millis(timeout_ms))?;
        print_report(&report, json);
        Ok(())
    }
}

#[derive(Args)]
pub struct Status {
    #[command(flatten)]
    system: SystemArg,
    #[arg(long)]
    json: bool,
}

impl Status {
    pub fn run(self, cfg: Option<&Path>) -> Result<(), Failure> {
        let Self { system, json } = self;
        let sys = system.load(cfg)?;
        print_report(&lifecycle::status(&sys), json);
        Ok(())
    }
}
