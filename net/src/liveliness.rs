//! Asking the network which liveliness tokens are live under a key expression: the drivers'
//! side of the machines' token queries ([`qfleet_common::protocol::TokenAsks`]), for a token
//! event that may have been missed.

use std::time::Duration;
use zenoh::Session;

/// Query the tokens live under `key` off the caller's task, waiting `timeout` for replies, and
/// hand the key of each live token to `on_token`. A query that cannot be sent is logged at
/// debug level: the machine asks again later if it still needs to.
pub fn ask(session: &Session, key: String, timeout: Duration, on_token: impl Fn(&str) + Send + 'static) {
    let session = session.clone();
    tokio::spawn(async move {
        let replies = match session.liveliness().get(&key).timeout(timeout).await {
            Ok(replies) => replies,
            Err(e) => {
                tracing::debug!("liveliness query on {key} not sent: {e}");
                return;
            }
        };
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                on_token(sample.key_expr().as_str());
            }
        }
    });
}
