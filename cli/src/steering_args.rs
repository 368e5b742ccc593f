//! Where a log's handwheel angle comes from (`hugdrl finetune`, `hugdrl
//! session --human log`): this project's STEERING frames, or a signal of the
//! car's own DBC (docs/logs.md).

use anyhow::{Context, Result};
use hugdrl_session::steering::SignalSteering;
use hugdrl_session::SteeringSource;

/// The steering signal's flags.
#[derive(clap::Args, Clone, Debug)]
pub struct SteeringArgs {
    /// The handwheel angle as a signal of the car's DBC,
    /// FILE.dbc:MESSAGE.SIGNAL (e.g. car.dbc:LWI_01.LWI_Lenkradwinkel);
    /// without it, the log's STEERING frames.
    #[arg(long, value_name = "FILE.dbc:MESSAGE.SIGNAL")]
    pub steering_signal: Option<String>,
    /// A separate sign signal in the same DBC (e.g.
    /// LWI_01.LWI_VZ_Lenkradwinkel): non-zero means a negative angle.
    #[arg(long, value_name = "MESSAGE.SIGNAL", requires = "steering_signal")]
    pub steering_sign: Option<String>,
    /// An alive counter in the angle's message (e.g. LWI_01.LWI_BZ): frames
    /// repeating it are not used, steps past one count frames lost.
    #[arg(long, value_name = "MESSAGE.SIGNAL", requires = "steering_signal")]
    pub steering_counter: Option<String>,
    /// Handwheel degrees per unit of the signal (-1 where the car counts
    /// right turns positive; this project's positive angle steers left).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true, requires = "steering_signal")]
    pub steering_scale: f64,
}

impl SteeringArgs {
    /// The source these flags name.
    ///
    /// # Errors
    /// A DBC or signal that cannot be used, named by its flag.
    pub fn source(&self) -> Result<SteeringSource> {
        let Some(spec) = &self.steering_signal else { return Ok(SteeringSource::Frames) };
        let s = SignalSteering::load(
            spec,
            self.steering_sign.as_deref(),
            self.steering_counter.as_deref(),
            self.steering_scale,
        )
        .with_context(|| format!("--steering-signal {spec}"))?;
        Ok(SteeringSource::Signal(Box::new(s)))
    }
}
