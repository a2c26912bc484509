//! The thread the agent's master runs its merge updates on, so that a long update (seconds
//! on a big map on a loaded robot computer) never holds up commands, local SLAM or mesh
//! input. One job at a time: the master submits an update, keeps serving, and takes the
//! result at a later poll. Channels are bounded (one job queued, two results).

use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError};
use std::time::Duration;

use super::merge_job::{MergeDone, MergeJob, compute};

/// What [`MergeWorker::try_take`] found.
#[derive(Debug)]
pub enum Taken {
    Done(Box<MergeDone>),
    /// Nothing finished yet.
    Pending,
    /// The thread is gone (it panicked): jobs in flight are lost.
    Dead,
}

/// See the module docs.
pub struct MergeWorker {
    jobs: SyncSender<Box<MergeJob>>,
    done: Receiver<MergeDone>,
}

impl std::fmt::Debug for MergeWorker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MergeWorker").finish_non_exhaustive()
    }
}

impl MergeWorker {
    /// Starts the thread (named `merge`); it ends when the worker is dropped.
    pub fn spawn() -> std::io::Result<Self> {
        let (jobs, job_rx) = std::sync::mpsc::sync_channel::<Box<MergeJob>>(1);
        let (done_tx, done) = std::sync::mpsc::sync_channel::<MergeDone>(2);
        std::thread::Builder::new()
            .name("merge".into())
            .spawn(move || {
                for job in job_rx {
                    if done_tx.send(compute(*job)).is_err() {
                        break;
                    }
                }
            })?;
        Ok(Self { jobs, done })
    }

    /// Queues a job; gives it back when one is already queued or the thread is gone.
    pub fn submit(&self, job: Box<MergeJob>) -> Result<(), Box<MergeJob>> {
        self.jobs.try_send(job).map_err(|e| match e {
            TrySendError::Full(j) | TrySendError::Disconnected(j) => j,
        })
    }

    /// A finished job, if any (never blocks).
    pub fn try_take(&self) -> Taken {
        match self.done.try_recv() {
            Ok(d) => Taken::Done(Box::new(d)),
            Err(TryRecvError::Empty) => Taken::Pending,
            Err(TryRecvError::Disconnected) => Taken::Dead,
        }
    }

    /// Waits up to `timeout` for a finished job (the agent's shutdown).
    pub fn wait(&self, timeout: Duration) -> Taken {
        match self.done.recv_timeout(timeout) {
            Ok(d) => Taken::Done(Box::new(d)),
            Err(RecvTimeoutError::Timeout) => Taken::Pending,
            Err(RecvTimeoutError::Disconnected) => Taken::Dead,
        }
    }
}
