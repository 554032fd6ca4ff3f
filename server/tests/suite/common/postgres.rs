//! A throwaway PostgreSQL cluster for one test (the store's [`ThrowawayCluster`]). A machine
//! without PostgreSQL fails the test, naming what to install: these tests are never skipped.

pub use wiprig_server::store::throwaway::ThrowawayCluster;

pub struct PgCluster;

impl PgCluster {
    /// A fresh cluster, running, with trust authentication on 127.0.0.1.
    pub fn start(_name: &str) -> ThrowawayCluster {
        ThrowawayCluster::start().unwrap_or_else(|e| panic!("{e}"))
    }
}
