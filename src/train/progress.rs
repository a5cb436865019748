//! What training reports while it runs. The trainer never prints: it sends [`TrainEvent`]s to a
//! [`Reporter`], and the edge renders them (the CLI as indicatif bars and lines; a test or the
//! panel may collect them).

/// One progress event of a training run.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainEvent {
    /// A stage begins (building data, an epoch, a pre-training epoch) with `total` steps; 0
    /// when the count is not known ahead (data building counts frame pairs as it goes).
    Begin {
        /// What the stage is, e.g. `vio-hard epoch 3/12`.
        label: String,
        /// Steps in the stage (0: unknown).
        total: u64,
    },
    /// `done` steps of the current stage are finished; `status` is the running loss and
    /// temperature (empty while building data).
    Step {
        /// Steps done.
        done: u64,
        /// Running status.
        status: String,
    },
    /// The current stage ended.
    End,
    /// A line for the user: an epoch's summary, an initialisation, a resume, an interruption.
    Note(String),
}

/// Where a training run sends its events: a callback shared by every stage.
#[derive(Clone, Copy)]
pub struct Reporter<'a> {
    sink: &'a (dyn Fn(TrainEvent) + Sync),
}

impl<'a> Reporter<'a> {
    /// Events go to `sink`.
    pub fn new(sink: &'a (dyn Fn(TrainEvent) + Sync)) -> Self {
        Self { sink }
    }

    /// Events are dropped.
    pub fn silent() -> Reporter<'static> {
        Reporter { sink: &|_| {} }
    }

    /// Starts a stage.
    pub fn begin(&self, label: String, total: u64) {
        (self.sink)(TrainEvent::Begin { label, total });
    }

    /// Progress within the stage.
    pub fn step(&self, done: u64, status: String) {
        (self.sink)(TrainEvent::Step { done, status });
    }

    /// Ends the stage.
    pub fn end(&self) {
        (self.sink)(TrainEvent::End);
    }

    /// A line for the user.
    pub fn note(&self, line: String) {
        (self.sink)(TrainEvent::Note(line));
    }
}
