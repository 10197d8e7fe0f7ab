//! Any bytes: the golden-trace reader (versions 1 to 3: plain, zlib and chunked bodies,
//! ingest, adopt and step records, frames as points or as depth images, truncated end
//! records) returns records or a located error, never panics; and `verify` (configuration, frame rebuild, replay) never panics either.
#![no_main]

use libfuzzer_sys::fuzz_target;
use precut_host::golden::format::TraceReader;

fuzz_target!(|data: &[u8]| {
    if let Ok(mut r) = TraceReader::new(data) {
        for _ in 0..1_000_000 {
            match r.next_record() {
                Ok(Some(_)) => {}
                Ok(None) => break,
                Err(e) => {
                    assert!(e.to_string().contains("byte"));
                    break;
                }
            }
        }
    }
    let _ = precut_host::golden::verify(data);
});
