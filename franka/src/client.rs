//! A blocking client for the SERL robot server: every call a POST with a timeout, commands
//! answered in text, getters in JSON.

use std::time::Duration;

use serde::Deserialize;

/// Why a call to the robot server failed; names the call and the server.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// No answer (refused, reset, timed out).
    #[error("{url}{call}: no answer from the robot server: {reason}")]
    Transport {
        /// The server.
        url: String,
        /// The route (`/getstate`).
        call: &'static str,
        /// What the HTTP client said.
        reason: String,
    },
    /// An answer other than 200.
    #[error("{url}{call}: the robot server answered {status}: {body}")]
    Status {
        /// The server.
        url: String,
        /// The route.
        call: &'static str,
        /// The HTTP status.
        status: u16,
        /// The start of its body.
        body: String,
    },
    /// A getter's answer that is not the JSON it should be.
    #[error("{url}{call}: malformed answer from the robot server ({reason}): {body}")]
    Malformed {
        /// The server.
        url: String,
        /// The route.
        call: &'static str,
        /// What is wrong with it.
        reason: String,
        /// The start of the body.
        body: String,
    },
}

/// The arm's state as `/getstate` reports it (base frame).
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct RobotState {
    /// TCP pose `[x, y, z, qx, qy, qz, qw]`.
    pub pose: Vec<f64>,
    /// TCP twist `[vx, vy, vz, wx, wy, wz]`.
    pub vel: Vec<f64>,
    /// Finger opening, 0 closed to 1 open.
    pub gripper_pos: f64,
}

impl RobotState {
    fn check(&self) -> Result<(), String> {
        if self.pose.len() != 7 || self.vel.len() != 6 {
            return Err(format!(
                "pose has {} values (7 expected), vel {} (6 expected)",
                self.pose.len(),
                self.vel.len()
            ));
        }
        if self
            .pose
            .iter()
            .chain(&self.vel)
            .chain(std::iter::once(&self.gripper_pos))
            .any(|v| !v.is_finite())
        {
            return Err("a value is not finite".into());
        }
        Ok(())
    }
}

/// A connection to one robot server.
#[derive(Clone)]
pub struct SerlClient {
    agent: ureq::Agent,
    url: String,
}

fn head(s: &str) -> String {
    s.chars().take(200).collect()
}

impl SerlClient {
    /// A client for the server at `url` (`http://HOST:5000`) whose calls give up after
    /// `timeout` seconds.
    pub fn new(url: &str, timeout: f64) -> Self {
        let agent = ureq::Agent::config_builder()
            .timeout_global(Some(Duration::from_secs_f64(timeout)))
            .http_status_as_error(false)
            .build()
            .into();
        Self {
            agent,
            url: url.trim_end_matches('/').to_string(),
        }
    }

    /// The server's address.
    pub fn url(&self) -> &str {
        &self.url
    }

    fn post(
        &self,
        call: &'static str,
        body: Option<serde_json::Value>,
    ) -> Result<String, ClientError> {
        let transport = |e: ureq::Error| ClientError::Transport {
            url: self.url.clone(),
            call,
            reason: e.to_string(),
        };
        let req = self.agent.post(format!("{}{call}", self.url));
        let mut resp = match body {
            Some(b) => req.send_json(&b),
            None => req.send_empty(),
        }
        .map_err(transport)?;
        let status = resp.status().as_u16();
        let text = resp.body_mut().read_to_string().map_err(transport)?;
        if status != 200 {
            return Err(ClientError::Status {
                url: self.url.clone(),
                call,
                status,
                body: head(&text),
            });
        }
        Ok(text)
    }

    /// `/getstate`: pose, velocity, fingers.
    pub fn state(&self) -> Result<RobotState, ClientError> {
        let call = "/getstate";
        let text = self.post(call, None)?;
        let malformed = |reason: String| ClientError::Malformed {
            url: self.url.clone(),
            call,
            reason,
            body: head(&text),
        };
        let s: RobotState = serde_json::from_str(&text).map_err(|e| malformed(e.to_string()))?;
        s.check().map_err(malformed)?;
        Ok(s)
    }

    /// `/pose`: a new pose target `[x, y, z, qx, qy, qz, qw]` for the impedance controller.
    pub fn pose(&self, arr: [f64; 7]) -> Result<(), ClientError> {
        self.post("/pose", Some(serde_json::json!({ "arr": arr })))
            .map(drop)
    }

    /// `/clearerr`: clears the controller's recoverable errors.
    pub fn clear_errors(&self) -> Result<(), ClientError> {
        self.post("/clearerr", None).map(drop)
    }

    /// `/close_gripper` or `/open_gripper`.
    pub fn gripper(&self, close: bool) -> Result<(), ClientError> {
        let call = if close {
            "/close_gripper"
        } else {
            "/open_gripper"
        };
        self.post(call, None).map(drop)
    }
}
