//! The recorder's chunks: cut into buffers allocated before the run, handed back when the sink
//! is busy, and every one of them delivered once, in the end.

use super::*;
use crate::metrics::Sample;
use std::sync::{Arc, Mutex};

/// A sink with `buffers` chunk buffers that takes a chunk only when `accept` says so, and
/// hands buffers back only when asked to (`returns`).
#[derive(Default)]
struct Picky {
    buffers: usize,
    accept: bool,
    returns: Arc<Mutex<Vec<Vec<Vec<f64>>>>>,
    during: Arc<Mutex<Vec<SeriesChunk>>>,
    after: Vec<SeriesChunk>,
    finished: bool,
}

impl RunSink for Picky {
    fn chunk_buffers(&self) -> usize {
        self.buffers
    }
    fn chunk(&mut self, chunk: SeriesChunk) -> Result<(), SeriesChunk> {
        if !self.accept {
            return Err(chunk);
        }
        self.during.lock().unwrap().push(chunk);
        Ok(())
    }
    fn recycled(&mut self) -> Option<Vec<Vec<f64>>> {
        self.returns.lock().unwrap().pop()
    }
    fn last_chunk(&mut self, chunk: SeriesChunk) {
        self.after.push(chunk);
    }
    fn finish(&mut self, _: &RunResult) {
        self.finished = true;
    }
}

fn spec() -> CampaignSpec {
    CampaignSpec::from_json(r#"{"name": "c", "scenarios": [{"name": "s", "duration_s": 30}]}"#)
        .unwrap()
}

fn push(rec: &mut Recorder<'_>, n: usize) {
    for _ in 0..n {
        let k = rec.series.len() as f64;
        let s = Sample {
            t: k,
            phi: k,
            ..Sample::default()
        };
        rec.record(&s, 0.3, 1.0);
    }
}

fn outcome() -> Outcome {
    Outcome {
        end: RunEnd::Completed,
        timing: TimingMetrics::default(),
        firmware: FirmwareIdentity {
            name: "t".into(),
            version: "0".into(),
            protocol_version: 1,
            capabilities: 0,
        },
        dut_reports: vec![],
        realtime: None,
        budget: None,
        host: None,
    }
}

#[test]
fn chunks_reuse_the_buffers_allocated_up_front_and_wait_for_the_end_when_none_is_free() {
    let spec = spec();
    let emulation = Emulation::new(&spec, 0).unwrap();
    let mut sink = Picky {
        buffers: 1,
        accept: true,
        ..Picky::default()
    };
    let (during, returns) = (sink.during.clone(), sink.returns.clone());
    let mut rec = Recorder::new(&emulation, &mut sink);
    push(&mut rec, CHUNK_SAMPLES);
    // The one buffer is out: the second chunk waits for the end.
    push(&mut rec, CHUNK_SAMPLES);
    assert_eq!(rec.deferred, 1);
    // Returned, it carries the third chunk: the same allocation, the new samples.
    let first = during.lock().unwrap().pop().unwrap();
    assert_eq!((first.index, first.first_sample), (0, 0));
    assert_eq!(first.columns[1][17], 17.0);
    let at = first.columns[0].as_ptr();
    returns.lock().unwrap().push(first.columns);
    push(&mut rec, CHUNK_SAMPLES + 100);
    let result = rec.finish(&spec, &emulation, outcome());
    assert_eq!(result.samples, 3 * CHUNK_SAMPLES + 100);
    let third = during.lock().unwrap().pop().unwrap();
    let after: Vec<_> = sink.after.iter().map(|c| (c.index, c.len())).collect();
    assert_eq!(third.index, 2);
    assert_eq!(third.columns[0].as_ptr(), at);
    assert_eq!(third.columns[1][0], (2 * CHUNK_SAMPLES) as f64);
    assert_eq!(after, [(1, CHUNK_SAMPLES), (3, 100)]);
    assert_eq!(sink.after[0].first_sample, CHUNK_SAMPLES);
    assert_eq!(sink.after[0].columns[1][5], (CHUNK_SAMPLES + 5) as f64);
    assert!(sink.finished);
}

#[test]
fn a_busy_sink_gets_every_chunk_after_the_run_in_order() {
    let spec = spec();
    let emulation = Emulation::new(&spec, 0).unwrap();
    let mut sink = Picky {
        buffers: 2,
        accept: false,
        ..Picky::default()
    };
    let mut rec = Recorder::new(&emulation, &mut sink);
    push(&mut rec, 2 * CHUNK_SAMPLES + 1);
    rec.finish(&spec, &emulation, outcome());
    assert!(sink.during.lock().unwrap().is_empty());
    let after: Vec<_> = sink.after.iter().map(|c| (c.index, c.len())).collect();
    assert_eq!(after, [(0, CHUNK_SAMPLES), (1, CHUNK_SAMPLES), (2, 1)]);
}
