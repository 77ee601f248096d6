//! Essential-task supervision: every essential thread or task holds an [`Essential`] guard;
//! when it ends (normally or by a panic unwinding) the guard tells the node, which then
//! stops with an error instead of running on with a dead part.

use tokio::sync::mpsc;

/// Reports the end of an essential task when dropped.
#[derive(Debug)]
pub struct Essential {
    name: &'static str,
    tx: mpsc::UnboundedSender<Exit>,
}

/// An essential task ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exit {
    /// Its name.
    pub name: &'static str,
    /// Whether it ended by panicking.
    pub panicked: bool,
}

/// Creates guards and the receiver the node watches.
#[derive(Debug, Clone)]
pub struct Supervisor {
    tx: mpsc::UnboundedSender<Exit>,
}

impl Supervisor {
    /// A supervisor and the receiver of exits.
    #[must_use]
    pub fn new() -> (Self, mpsc::UnboundedReceiver<Exit>) {
        let (tx, rx) = mpsc::unbounded_channel();
        (Self { tx }, rx)
    }

    /// A guard for the task `name`.
    #[must_use]
    pub fn guard(&self, name: &'static str) -> Essential {
        Essential {
            name,
            tx: self.tx.clone(),
        }
    }
}

impl Drop for Essential {
    fn drop(&mut self) {
        let _ = self.tx.send(Exit {
            name: self.name,
            panicked: std::thread::panicking(),
        });
    }
}

/// Resolves once the stop flag is set (or its sender is gone). Unlike
/// `watch::Receiver::wait_for` it holds no borrow of the value, so it can sit in a
/// `select!` of a `Send` future.
pub async fn stopped(stop: &mut tokio::sync::watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
}
