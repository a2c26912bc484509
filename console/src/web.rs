//! The web UI's files, embedded in the binary (no front-end build step), and their gzip
//! forms (made once, on first use): on a thin link to the operator's laptop the page
//! loads in a third of the bytes.

use std::io::Write;
use std::sync::OnceLock;

const INDEX_HTML: &str = include_str!("web/index.html");
const APP_JS: &str = include_str!("web/app.js");
const STYLE_CSS: &str = include_str!("web/style.css");

/// One UI file.
#[derive(Debug, Clone, Copy)]
pub(crate) struct WebFile {
    pub body: &'static str,
    pub content_type: &'static str,
    slot: usize,
}

const FILES: [(&str, &str, &str); 3] = [
    ("index.html", INDEX_HTML, "text/html; charset=utf-8"),
    ("app.js", APP_JS, "text/javascript; charset=utf-8"),
    ("style.css", STYLE_CSS, "text/css; charset=utf-8"),
];

static GZIPPED: [OnceLock<Option<Vec<u8>>>; 3] =
    [OnceLock::new(), OnceLock::new(), OnceLock::new()];

/// The UI file called `name`.
pub(crate) fn file(name: &str) -> Option<WebFile> {
    FILES
        .iter()
        .enumerate()
        .find(|(_, (n, _, _))| *n == name)
        .map(|(slot, &(_, body, content_type))| WebFile {
            body,
            content_type,
            slot,
        })
}

impl WebFile {
    /// The body gzip-compressed (`None` only if compression failed, then the plain body
    /// is served).
    pub fn gzipped(&self) -> Option<&'static [u8]> {
        GZIPPED[self.slot]
            .get_or_init(|| gzip(self.body.as_bytes()))
            .as_deref()
    }
}

fn gzip(bytes: &[u8]) -> Option<Vec<u8>> {
    let mut encoder = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    encoder.write_all(bytes).ok()?;
    encoder.finish().ok()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use std::io::Read;

    use super::*;

    #[test]
    fn every_file_gzips_and_unzips_to_itself_in_fewer_bytes() {
        for (name, body, _) in FILES {
            let f = file(name).unwrap();
            let gz = f.gzipped().unwrap();
            assert!(
                gz.len() < body.len(),
                "{name}: {} >= {}",
                gz.len(),
                body.len()
            );
            let mut back = String::new();
            flate2::read::GzDecoder::new(gz)
                .read_to_string(&mut back)
                .unwrap();
            assert_eq!(back, body, "{name}");
        }
        assert!(file("secret.txt").is_none());
    }
}
