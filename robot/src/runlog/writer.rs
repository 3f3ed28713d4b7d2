//! The run-log writer: the control loop hands records to a bounded queue and a writer thread
//! puts them in segment files, so storage never blocks a cycle.
//!
//! Segments are written as `NNNNNN.rlog.tmp` and closed on rotation (by size or age) or at the
//! end of the run: fsync, rename to `NNNNNN.rlog`, fsync of the directory. Sync policy while a
//! segment is open: fdatasync once `sync_every` has passed or `sync_every_bytes` were written
//! since the last sync, whichever comes first. On power loss the open segment loses at most
//! what was written since its last sync, plus what sat in the queue; every record before that
//! survives, and the next start salvages the `.tmp` ([`salvage_dir`]).
//!
//! Back-pressure: camera frames may fill only half the queue and a bounded number of bytes, so
//! when storage falls behind they are dropped first (and counted). If other records still cannot
//! be queued for `overflow_grace`, or the storage is full, the run ends: an End record says why,
//! and [`RunLogWriter::halted`] tells the loop to stop the robot.

use super::RunLogError;
use shared::runlog::{
    decode_segment, encode_frame, encode_segment_header, CameraFrame, End, EndReason, FrameError,
    Header, Ranges, Record, SegmentHeader, FORMAT_VERSION,
};
use std::fs::{self, File, OpenOptions};
use std::io::{self, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub const SEGMENT_SUFFIX: &str = ".rlog";
pub const OPEN_SUFFIX: &str = ".rlog.tmp";
/// Space held back in a file of its own, freed when the storage fills so the End record fits.
const RESERVE_FILE: &str = "reserve.bin";
/// Scan buffers the writer hands back for reuse: the loop allocates a scan's ranges only while
/// this many are in flight (start-up, or storage behind).
const RECYCLED_SCANS: usize = 16;

#[derive(Debug, Clone)]
pub struct WriterConfig {
    /// Records the queue holds; camera frames may use half of it.
    pub queue_records: usize,
    /// Camera-frame bytes allowed in the queue at once.
    pub frame_bytes_in_flight: usize,
    pub segment_max_bytes: u64,
    pub segment_max_age: Duration,
    pub sync_every: Duration,
    pub sync_every_bytes: u64,
    /// Non-frame records failing to queue for this long end the run.
    pub overflow_grace: Duration,
    pub reserve_bytes: u64,
    pub faults: StorageFaults,
}

impl Default for WriterConfig {
    fn default() -> Self {
        Self {
            // 40 Hz × ~8 records per cycle: about 6 s of control records.
            queue_records: 2048,
            // About 32 camera frames of 500 kB: 3 s at 10 Hz.
            frame_bytes_in_flight: 16 << 20,
            segment_max_bytes: 128 << 20,
            segment_max_age: Duration::from_secs(120),
            sync_every: Duration::from_millis(500),
            sync_every_bytes: 8 << 20,
            overflow_grace: Duration::from_secs(1),
            reserve_bytes: 64 << 10,
            faults: StorageFaults::default(),
        }
    }
}

/// Storage trouble on demand, for tests and benchmarks; the default is none.
#[derive(Debug, Clone, Copy, Default)]
pub struct StorageFaults {
    /// The device holds this many bytes in all (segments and reserve); writes beyond fail as
    /// ENOSPC would.
    pub byte_budget: Option<u64>,
    /// Writes go no faster than this.
    pub bytes_per_s: Option<u64>,
}

/// What the writer did, when it is done.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WriterReport {
    pub records: u64,
    pub bytes: u64,
    pub segments: u32,
    pub frames_dropped: u64,
    pub records_dropped: u64,
    pub syncs: u64,
    pub end: Option<EndReason>,
}

struct Shared {
    frames_dropped: AtomicU64,
    records_dropped: AtomicU64,
    queued: AtomicUsize,
    frame_bytes: AtomicUsize,
    halted: AtomicBool,
    halt_reason: Mutex<Option<EndReason>>,
}

impl Shared {
    fn halt(&self, reason: EndReason) {
        if let Ok(mut r) = self.halt_reason.lock() {
            r.get_or_insert(reason);
        }
        self.halted.store(true, Ordering::Release);
    }

    fn reason(&self) -> Option<EndReason> {
        if !self.halted.load(Ordering::Acquire) {
            return None;
        }
        self.halt_reason.lock().ok().and_then(|r| r.clone())
    }
}

enum Msg {
    Record(Record),
    Finish { reason: EndReason, stamp_ns: u64 },
}

/// The control loop's handle on the log.
pub struct RunLogWriter {
    tx: Option<SyncSender<Msg>>,
    /// Scan ranges written and handed back by the writer thread.
    recycled: Receiver<Ranges>,
    /// Scan buffers [`RunLogWriter::scan_ranges`] had to allocate: none came back in time.
    scan_buffers_new: u64,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<Result<WriterReport, RunLogError>>>,
    overflow_since: Option<Instant>,
    overflow_grace: Duration,
    frame_slots: usize,
    frame_bytes_limit: usize,
    last_stamp_ns: u64,
}

impl RunLogWriter {
    /// Starts a run in `dir` (created if missing) with `header` as its first record. An
    /// unfinished segment left there by a killed writer is salvaged first; a directory that
    /// already holds another run's log is refused.
    pub fn create(dir: &Path, header: Header, config: WriterConfig) -> Result<Self, RunLogError> {
        fs::create_dir_all(dir).map_err(RunLogError::io(dir))?;
        let salvaged = salvage_dir(dir)?;
        if let Some(existing) = super::reader::segment_paths(dir)?.first() {
            return Err(RunLogError::NotEmpty {
                dir: dir.to_owned(),
                existing: existing.clone(),
                salvaged: salvaged.len(),
            });
        }
        let budget = Arc::new(Budget::new(config.faults));
        reserve(dir, config.reserve_bytes, &budget)?;
        let run_id = header.run_id.clone();
        let stamp = header.start_monotonic_ns;
        let mut segment = Segment::open(dir, &run_id, 0, Arc::clone(&budget))?;
        let mut frame = Vec::new();
        encode_frame(&Record::Header(Box::new(header)), &mut frame)?;
        segment
            .append(&frame)
            .map_err(RunLogError::io(&segment.tmp_path))?;
        // The header is what makes the directory a run: on disk before the first cycle.
        segment
            .file
            .sync_data()
            .map_err(RunLogError::io(&segment.tmp_path))?;

        let (tx, rx) = sync_channel(config.queue_records.max(2));
        let (recycle, recycled) = sync_channel(RECYCLED_SCANS);
        let shared = Arc::new(Shared {
            frames_dropped: AtomicU64::new(0),
            records_dropped: AtomicU64::new(0),
            queued: AtomicUsize::new(0),
            frame_bytes: AtomicUsize::new(0),
            halted: AtomicBool::new(false),
            halt_reason: Mutex::new(None),
        });
        let thread = {
            let shared = Arc::clone(&shared);
            let worker = Worker {
                dir: dir.to_owned(),
                run_id,
                config: config.clone(),
                segment: Some(segment),
                budget,
                report: WriterReport {
                    records: 1,
                    bytes: frame.len() as u64,
                    segments: 1,
                    ..WriterReport::default()
                },
                shared,
                frame: Vec::new(),
                recycle,
                last_stamp_ns: stamp,
            };
            std::thread::Builder::new()
                .name("runlog-writer".into())
                .spawn(move || worker.run(rx))
                .map_err(RunLogError::io(dir))?
        };
        Ok(Self {
            tx: Some(tx),
            recycled,
            scan_buffers_new: 0,
            shared,
            thread: Some(thread),
            overflow_since: None,
            overflow_grace: config.overflow_grace,
            frame_slots: (config.queue_records / 2).max(1),
            frame_bytes_limit: config.frame_bytes_in_flight,
            last_stamp_ns: stamp,
        })
    }

    /// Queues a record without blocking; false if it was not logged (the run is ending).
    pub fn record(&mut self, record: Record) -> bool {
        self.last_stamp_ns = self.last_stamp_ns.max(record.stamp_ns());
        if self.shared.halted.load(Ordering::Acquire) {
            self.shared.records_dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        let sent = self.send(record);
        if sent {
            // Caught up only once the queue is back under half: a queue that loses records,
            // drains one and fills again is still overflowing.
            if self.shared.queued.load(Ordering::Acquire) < self.frame_slots {
                self.overflow_since = None;
            }
        } else {
            self.shared.records_dropped.fetch_add(1, Ordering::Relaxed);
            let since = *self.overflow_since.get_or_insert_with(Instant::now);
            if since.elapsed() >= self.overflow_grace {
                self.shared.halt(EndReason::QueueOverflow);
            }
        }
        sent
    }

    /// A scan-ranges buffer to fill ([`Ranges::set_from_metres`]) and log: one the writer has
    /// written and handed back, or a new one when none is back yet.
    pub fn scan_ranges(&mut self) -> Ranges {
        self.recycled.try_recv().unwrap_or_else(|_| {
            self.scan_buffers_new += 1;
            Ranges::Millimetres(Vec::new())
        })
    }

    /// How many scan buffers were allocated rather than reused: about the queue's depth at
    /// start-up, growing only while storage is behind.
    pub fn scan_buffers_new(&self) -> u64 {
        self.scan_buffers_new
    }

    /// Queues a camera frame unless storage is behind; dropped frames are counted.
    pub fn frame(&mut self, frame: CameraFrame) -> bool {
        self.last_stamp_ns = self.last_stamp_ns.max(frame.stamp_ns);
        let len = frame.jpeg.len();
        let room = !self.shared.halted.load(Ordering::Acquire)
            && self.shared.queued.load(Ordering::Acquire) < self.frame_slots
            && self.shared.frame_bytes.load(Ordering::Acquire) + len <= self.frame_bytes_limit;
        if !room {
            self.shared.frames_dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        self.shared.frame_bytes.fetch_add(len, Ordering::AcqRel);
        if self.send(Record::CameraFrame(frame)) {
            true
        } else {
            self.shared.frame_bytes.fetch_sub(len, Ordering::AcqRel);
            self.shared.frames_dropped.fetch_add(1, Ordering::Relaxed);
            false
        }
    }

    fn send(&self, record: Record) -> bool {
        let Some(tx) = &self.tx else { return false };
        self.shared.queued.fetch_add(1, Ordering::AcqRel);
        match tx.try_send(Msg::Record(record)) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.shared.queued.fetch_sub(1, Ordering::AcqRel);
                false
            }
        }
    }

    /// Set once storage ended the run (full, failing or too slow): the robot must stop.
    pub fn halted(&self) -> Option<EndReason> {
        self.shared.reason()
    }

    pub fn frames_dropped(&self) -> u64 {
        self.shared.frames_dropped.load(Ordering::Relaxed)
    }

    /// Ends the run (unless storage already did): writes the End record, closes the segment and
    /// waits for the writer thread.
    pub fn finish(mut self, reason: EndReason) -> Result<WriterReport, RunLogError> {
        let stamp_ns = self.last_stamp_ns;
        if let Some(tx) = self.tx.take() {
            // Blocking is right here: the loop is over and the queue must drain.
            let _ = tx.send(Msg::Finish { reason, stamp_ns });
        }
        self.join()
    }

    fn join(&mut self) -> Result<WriterReport, RunLogError> {
        self.tx = None;
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| RunLogError::WriterPanicked)?,
            None => Err(RunLogError::WriterPanicked),
        }
    }
}

impl Drop for RunLogWriter {
    /// Dropped without `finish` (an error path): the queue drains and the segment closes as a
    /// stopped run, so nothing is left open.
    fn drop(&mut self) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Msg::Finish {
                reason: EndReason::Stopped,
                stamp_ns: self.last_stamp_ns,
            });
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
    }
}

struct Worker {
    dir: PathBuf,
    run_id: String,
    config: WriterConfig,
    segment: Option<Segment>,
    budget: Arc<Budget>,
    report: WriterReport,
    shared: Arc<Shared>,
    frame: Vec<u8>,
    recycle: SyncSender<Ranges>,
    last_stamp_ns: u64,
}

impl Worker {
    fn run(mut self, rx: Receiver<Msg>) -> Result<WriterReport, RunLogError> {
        let (reason, stamp_ns) = loop {
            if let Some(reason) = self.shared.reason() {
                // The producer gave up on the queue: log what is queued, then end.
                while let Ok(msg) = rx.try_recv() {
                    if let Msg::Record(r) = msg {
                        self.dequeued(&r);
                        self.write(r)?;
                    }
                }
                break (reason, self.last_stamp_ns);
            }
            match rx.recv_timeout(self.config.sync_every) {
                Ok(Msg::Record(r)) => {
                    self.dequeued(&r);
                    if let Err(e) = self.write(r) {
                        match e {
                            Fault::Full => break (EndReason::StorageFull, self.last_stamp_ns),
                            Fault::Other(e) => {
                                break (EndReason::StorageError(e.to_string()), self.last_stamp_ns)
                            }
                        }
                    }
                }
                Ok(Msg::Finish { reason, stamp_ns }) => break (reason, stamp_ns),
                Err(RecvTimeoutError::Timeout) => self.sync_if_due()?,
                Err(RecvTimeoutError::Disconnected) => {
                    break (EndReason::Stopped, self.last_stamp_ns)
                }
            }
        };
        let storage_ended = matches!(
            reason,
            EndReason::StorageFull | EndReason::StorageError(_) | EndReason::QueueOverflow
        );
        if storage_ended {
            self.shared.halt(reason.clone());
            if reason == EndReason::StorageFull {
                // Frees the reserve so the End record fits.
                if fs::remove_file(self.dir.join(RESERVE_FILE)).is_ok() {
                    self.budget.release(self.config.reserve_bytes);
                }
            }
        }
        let end = End {
            stamp_ns,
            reason: reason.clone(),
            frames_dropped: self.shared.frames_dropped.load(Ordering::Relaxed),
            records_dropped: self.shared.records_dropped.load(Ordering::Relaxed),
        };
        self.frame.clear();
        encode_frame(&Record::End(end), &mut self.frame)?;
        if let Some(mut s) = self.segment.take() {
            let path = s.tmp_path.clone();
            s.append(&self.frame).map_err(RunLogError::io(&path))?;
            self.report.records += 1;
            self.report.bytes += self.frame.len() as u64;
            s.close(&self.dir).map_err(RunLogError::io(&path))?;
            self.report.syncs += 1;
        }
        let _ = fs::remove_file(self.dir.join(RESERVE_FILE));
        sync_dir(&self.dir)?;
        // Anything queued after the end is not logged: count it.
        drop(rx);
        self.report.frames_dropped = self.shared.frames_dropped.load(Ordering::Relaxed);
        self.report.records_dropped = self.shared.records_dropped.load(Ordering::Relaxed);
        self.report.end = Some(reason);
        Ok(self.report)
    }

    fn dequeued(&self, r: &Record) {
        self.shared.queued.fetch_sub(1, Ordering::AcqRel);
        if let Record::CameraFrame(f) = r {
            self.shared
                .frame_bytes
                .fetch_sub(f.jpeg.len(), Ordering::AcqRel);
        }
    }

    fn write(&mut self, record: Record) -> Result<(), Fault> {
        self.last_stamp_ns = self.last_stamp_ns.max(record.stamp_ns());
        self.frame.clear();
        if encode_frame(&record, &mut self.frame).is_err() {
            // Over the record limit (an absurd camera frame): not loggable, counted.
            let counter = match record {
                Record::CameraFrame(_) => &self.shared.frames_dropped,
                _ => &self.shared.records_dropped,
            };
            counter.fetch_add(1, Ordering::Relaxed);
            return Ok(());
        }
        let Some(seg) = self.segment.as_mut() else {
            return Ok(());
        };
        let due = seg.written + self.frame.len() as u64 > self.config.segment_max_bytes
            || seg.opened.elapsed() >= self.config.segment_max_age;
        if due && seg.records > 0 {
            self.rotate().map_err(Fault::from_log)?;
        }
        let Some(seg) = self.segment.as_mut() else {
            return Ok(());
        };
        seg.append(&self.frame).map_err(Fault::from_io)?;
        self.report.records += 1;
        self.report.bytes += self.frame.len() as u64;
        if let Record::Scan(scan) = record {
            // Full (the loop has enough) or gone (the loop is over): the buffer is freed here.
            let _ = self.recycle.try_send(scan.ranges);
        }
        self.sync_if_due().map_err(Fault::from_log)
    }

    fn sync_if_due(&mut self) -> Result<(), RunLogError> {
        let Some(seg) = self.segment.as_mut() else {
            return Ok(());
        };
        if seg.unsynced > 0
            && (seg.unsynced >= self.config.sync_every_bytes
                || seg.last_sync.elapsed() >= self.config.sync_every)
        {
            seg.file
                .sync_data()
                .map_err(RunLogError::io(&seg.tmp_path))?;
            seg.unsynced = 0;
            seg.last_sync = Instant::now();
            self.report.syncs += 1;
        }
        Ok(())
    }

    /// Opens the next segment before closing the current one, so that if the storage is full
    /// the End record still has a segment to go in.
    fn rotate(&mut self) -> Result<(), RunLogError> {
        let Some(index) = self.segment.as_ref().map(|s| s.index + 1) else {
            return Ok(());
        };
        let next = Segment::open(&self.dir, &self.run_id, index, Arc::clone(&self.budget))?;
        self.report.bytes += next.written;
        self.report.segments += 1;
        if let Some(old) = self.segment.replace(next) {
            let path = old.tmp_path.clone();
            old.close(&self.dir).map_err(RunLogError::io(&path))?;
            self.report.syncs += 1;
        }
        Ok(())
    }
}

enum Fault {
    Full,
    Other(RunLogError),
}

impl Fault {
    fn from_io(e: io::Error) -> Self {
        if is_storage_full(&e) {
            Fault::Full
        } else {
            Fault::Other(RunLogError::Io {
                path: PathBuf::new(),
                source: e,
            })
        }
    }

    fn from_log(e: RunLogError) -> Self {
        match e {
            RunLogError::Io { source, .. } if is_storage_full(&source) => Fault::Full,
            e => Fault::Other(e),
        }
    }
}

impl From<Fault> for RunLogError {
    fn from(f: Fault) -> Self {
        match f {
            Fault::Full => RunLogError::Io {
                path: PathBuf::new(),
                source: io::Error::from(io::ErrorKind::StorageFull),
            },
            Fault::Other(e) => e,
        }
    }
}

/// ENOSPC, or the simulated budget running out.
fn is_storage_full(e: &io::Error) -> bool {
    e.kind() == io::ErrorKind::StorageFull
}

/// Free space as the writer sees it: unlimited on real storage unless a fault sets a budget.
/// Shared by the segments, which the writer thread alone uses.
struct Budget {
    faults: StorageFaults,
    used: AtomicU64,
}

impl Budget {
    fn new(faults: StorageFaults) -> Self {
        Self {
            faults,
            used: AtomicU64::new(0),
        }
    }

    /// Claims `len` bytes, sleeping as slow storage would; fails as a full device does.
    fn claim(&self, len: usize) -> io::Result<()> {
        if let Some(rate) = self.faults.bytes_per_s.filter(|&r| r > 0) {
            std::thread::sleep(Duration::from_secs_f64(len as f64 / rate as f64));
        }
        let used = self.used.load(Ordering::Relaxed);
        if let Some(limit) = self.faults.byte_budget {
            if used + len as u64 > limit {
                return Err(io::Error::from(io::ErrorKind::StorageFull));
            }
        }
        self.used.store(used + len as u64, Ordering::Relaxed);
        Ok(())
    }

    fn release(&self, len: u64) {
        let used = self.used.load(Ordering::Relaxed);
        self.used.store(used.saturating_sub(len), Ordering::Relaxed);
    }
}

fn reserve(dir: &Path, bytes: u64, budget: &Budget) -> Result<(), RunLogError> {
    if bytes == 0 {
        return Ok(());
    }
    let path = dir.join(RESERVE_FILE);
    budget
        .claim(bytes as usize)
        .map_err(RunLogError::io(&path))?;
    let mut f = File::create(&path).map_err(RunLogError::io(&path))?;
    f.write_all(&vec![0; bytes as usize])
        .and_then(|()| f.sync_all())
        .map_err(RunLogError::io(&path))
}

struct Segment {
    index: u32,
    file: File,
    tmp_path: PathBuf,
    written: u64,
    records: u64,
    /// End of the last complete frame: a failed write is cut back to here.
    good_len: u64,
    unsynced: u64,
    last_sync: Instant,
    opened: Instant,
    budget: Arc<Budget>,
}

impl Segment {
    fn open(
        dir: &Path,
        run_id: &str,
        index: u32,
        budget: Arc<Budget>,
    ) -> Result<Self, RunLogError> {
        let tmp_path = dir.join(format!("{index:06}{OPEN_SUFFIX}"));
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp_path)
            .map_err(RunLogError::io(&tmp_path))?;
        let now = Instant::now();
        let mut seg = Self {
            index,
            file,
            tmp_path,
            written: 0,
            records: 0,
            good_len: 0,
            unsynced: 0,
            last_sync: now,
            opened: now,
            budget,
        };
        let header = encode_segment_header(&SegmentHeader {
            format_version: FORMAT_VERSION,
            segment_index: index,
            run_id: run_id.to_owned(),
        })?;
        if let Err(e) = seg.write_bytes(&header) {
            // Nothing in it: leave no empty segment behind.
            let _ = fs::remove_file(&seg.tmp_path);
            return Err(RunLogError::io(&seg.tmp_path)(e));
        }
        // The new name must survive a crash, or salvage would not find the segment.
        sync_dir(dir)?;
        Ok(seg)
    }

    fn append(&mut self, frame: &[u8]) -> io::Result<()> {
        self.write_bytes(frame)?;
        self.records += 1;
        Ok(())
    }

    fn write_bytes(&mut self, bytes: &[u8]) -> io::Result<()> {
        let result = self
            .budget
            .claim(bytes.len())
            .and_then(|()| self.file.write_all(bytes));
        if let Err(e) = result {
            // A partial frame would read as damage: cut it off (best effort; the reader
            // stops at it anyway).
            let _ = self.file.set_len(self.good_len);
            let _ = self.file.seek(SeekFrom::Start(self.good_len));
            return Err(e);
        }
        self.written += bytes.len() as u64;
        self.good_len = self.written;
        self.unsynced += bytes.len() as u64;
        Ok(())
    }

    /// fsync, rename to the final name, fsync the directory.
    fn close(self, dir: &Path) -> io::Result<()> {
        self.file.sync_all()?;
        let done = dir.join(format!("{:06}{SEGMENT_SUFFIX}", self.index));
        fs::rename(&self.tmp_path, &done)?;
        File::open(dir)?.sync_all()
    }
}

fn sync_dir(dir: &Path) -> Result<(), RunLogError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(RunLogError::io(dir))
}

/// One unfinished segment made whole.
#[derive(Debug, Clone, PartialEq)]
pub struct Salvaged {
    /// The closed segment, or `None` when not even its segment header had been written
    /// (the empty file is removed).
    pub path: Option<PathBuf>,
    pub records: usize,
    /// Bytes cut off after the last complete record.
    pub cut_bytes: u64,
}

/// Closes every `.rlog.tmp` in `dir`: truncated after its last complete valid record, synced
/// and renamed to `.rlog`.
pub fn salvage_dir(dir: &Path) -> Result<Vec<Salvaged>, RunLogError> {
    let mut out = Vec::new();
    let mut open: Vec<PathBuf> = Vec::new();
    for entry in fs::read_dir(dir).map_err(RunLogError::io(dir))? {
        let path = entry.map_err(RunLogError::io(dir))?.path();
        if path
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.ends_with(OPEN_SUFFIX))
        {
            open.push(path);
        }
    }
    open.sort();
    for tmp in open {
        let bytes = fs::read(&tmp).map_err(RunLogError::io(&tmp))?;
        let contents = match decode_segment(&bytes) {
            Ok(c) => c,
            Err(FrameError::ShortHeader) => {
                // Killed before the segment header was complete: it holds nothing.
                fs::remove_file(&tmp).map_err(RunLogError::io(&tmp))?;
                out.push(Salvaged {
                    path: None,
                    records: 0,
                    cut_bytes: bytes.len() as u64,
                });
                continue;
            }
            Err(e) => {
                return Err(RunLogError::Segment {
                    path: tmp,
                    source: e,
                })
            }
        };
        let f = OpenOptions::new()
            .write(true)
            .open(&tmp)
            .map_err(RunLogError::io(&tmp))?;
        f.set_len(contents.valid_len as u64)
            .and_then(|()| f.sync_all())
            .map_err(RunLogError::io(&tmp))?;
        let name = tmp
            .file_name()
            .and_then(|n| n.to_str())
            .map(|n| n.trim_end_matches(".tmp").to_owned())
            .unwrap_or_default();
        let done = tmp.with_file_name(name);
        fs::rename(&tmp, &done).map_err(RunLogError::io(&tmp))?;
        out.push(Salvaged {
            path: Some(done),
            records: contents.records.len(),
            cut_bytes: (bytes.len() - contents.valid_len) as u64,
        });
    }
    if !out.is_empty() {
        sync_dir(dir)?;
    }
    Ok(out)
}
