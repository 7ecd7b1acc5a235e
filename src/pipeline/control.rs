//! Requests to a running bridge from outside its run loop (the Foxglove app's services): each
//! a [`Call`] with a one-shot reply, taken by the run loop between reads ([`super::Run`]'s
//! `with_control`). Board commands are answered with the board's acknowledgement.

use tokio::sync::{mpsc, oneshot};

/// Longest wait for the board's acknowledgement of a request, s: then the request is
/// answered as unanswered.
pub const ANSWER_WAIT_S: f64 = 1.5;

/// What a person asks of a running bridge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// Ask the board to start streaming (protocol `start`, SPEC section 5); answered with
    /// its acknowledgement.
    Start,
    /// End the run as a signal does: the board is stopped and the link drained; answered
    /// once the board acknowledged the stop (or answered none of them).
    Stop,
    /// Ask the board for a new sample rate (protocol `set-rate`); answered with its
    /// acknowledgement, the new board info follows.
    SetRate {
        /// The rate, Hz.
        hz: u32,
    },
    /// A zero-rate update over the next `seconds` of board time: the array is held still.
    ZeroRate {
        /// How long, s of board time from the last sample.
        seconds: f64,
    },
    /// The live estimator started afresh at the next sample (its drifts forgotten).
    ResetEstimator,
}

impl Request {
    /// The request of a service call or an MQTT command named `name` (`start`, `stop`,
    /// `set_rate` {"hz"}, `zero_rate` {"seconds"}, `reset_estimator`), from its JSON payload
    /// (an empty payload: `{}`).
    pub fn from_json(name: &str, payload: &[u8]) -> Result<Request, String> {
        let v: serde_json::Value = if payload.iter().all(u8::is_ascii_whitespace) {
            serde_json::json!({})
        } else {
            serde_json::from_slice(payload)
                .map_err(|e| format!("{name}: request is not JSON: {e}"))?
        };
        let field = |k: &str| {
            v.get(k)
                .and_then(serde_json::Value::as_f64)
                .ok_or_else(|| format!("{name}: request needs a number `{k}`"))
        };
        Ok(match name {
            "start" => Request::Start,
            "stop" => Request::Stop,
            "set_rate" => {
                let hz = field("hz")?;
                if !(hz >= 1.0 && hz <= f64::from(u32::MAX) && hz.fract() == 0.0) {
                    return Err(format!(
                        "set_rate: hz must be a whole number of Hz, at least 1 (got {hz})"
                    ));
                }
                Request::SetRate { hz: hz as u32 }
            }
            "zero_rate" => Request::ZeroRate {
                seconds: field("seconds")?,
            },
            "reset_estimator" => Request::ResetEstimator,
            _ => return Err(format!("no request {name}")),
        })
    }

    /// Its name, as the services and the log call it.
    pub fn name(&self) -> &'static str {
        match self {
            Request::Start => "start",
            Request::Stop => "stop",
            Request::SetRate { .. } => "set_rate",
            Request::ZeroRate { .. } => "zero_rate",
            Request::ResetEstimator => "reset_estimator",
        }
    }
}

/// The answer to a [`Request`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Reply {
    /// Done (the board acknowledged it with `ok`, or the bridge did it).
    pub ok: bool,
    /// The board's acknowledgement status (`ok`, `busy`, `bad argument`, `unknown
    /// command`), when the board answered.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ack: Option<&'static str>,
    /// What happened, for people.
    pub message: String,
}

impl Reply {
    /// Done by the bridge itself.
    pub fn done(message: impl Into<String>) -> Reply {
        Reply {
            ok: true,
            ack: None,
            message: message.into(),
        }
    }

    /// Refused or failed, with why.
    pub fn failed(message: impl Into<String>) -> Reply {
        Reply {
            ok: false,
            ack: None,
            message: message.into(),
        }
    }
}

/// A request and where its answer goes.
#[derive(Debug)]
pub struct Call {
    /// The request.
    pub request: Request,
    /// The answer, once known (a dropped receiver is no error).
    pub reply: oneshot::Sender<Reply>,
}

/// The sending side, held by whoever takes requests (cheap to clone).
#[derive(Debug, Clone)]
pub struct Controller(mpsc::Sender<Call>);

/// The run loop's side.
pub type Calls = mpsc::Receiver<Call>;

/// A controller and the receiver the run loop takes.
pub fn channel() -> (Controller, Calls) {
    let (tx, rx) = mpsc::channel(16);
    (Controller(tx), rx)
}

impl Controller {
    /// Sends `request` and hands back where its answer will come; `None` when the run is
    /// over or too many requests wait.
    pub fn send(&self, request: Request) -> Option<oneshot::Receiver<Reply>> {
        let (reply, rx) = oneshot::channel();
        self.0.try_send(Call { request, reply }).ok()?;
        Some(rx)
    }

    /// Sends `request` and waits for its answer.
    pub async fn call(&self, request: Request) -> Reply {
        match self.send(request) {
            Some(rx) => rx
                .await
                .unwrap_or_else(|_| Reply::failed("the run ended before answering")),
            None => Reply::failed("the run is not taking requests (over, or too many waiting)"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_from_json_and_bad_ones_say_why() {
        assert_eq!(Request::from_json("stop", b""), Ok(Request::Stop));
        assert_eq!(
            Request::from_json("set_rate", br#"{"hz": 500}"#),
            Ok(Request::SetRate { hz: 500 })
        );
        assert_eq!(
            Request::from_json("zero_rate", br#"{"seconds": 2.5}"#),
            Ok(Request::ZeroRate { seconds: 2.5 })
        );
        let e = Request::from_json("set_rate", br#"{"hz": 0.5}"#).unwrap_err();
        assert!(e.contains("whole number"), "{e}");
        let e = Request::from_json("zero_rate", b"{}").unwrap_err();
        assert!(e.contains("`seconds`"), "{e}");
        let e = Request::from_json("start", b"{nope").unwrap_err();
        assert!(e.contains("not JSON"), "{e}");
    }
}
