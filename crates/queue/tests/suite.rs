//! The shared job-queue contract ([`tdsearch_queue::suite`]) run against the embedded queue.

use tdsearch_queue::{suite, SledQueue, Store};

#[test]
fn sled_queue_keeps_the_job_queue_contract() {
    suite::run_all(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        (SledQueue::new(&store), dir)
    });
}
