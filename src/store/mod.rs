//! A SPARQL 1.1 Protocol client: the HTTP plumbing of `--kb-endpoint`, `--record-to
//! URL`, `kb push` and `stats` (docs/STORE.md).
//!
//! It speaks HTTP only (ureq, blocking, no TLS built in), never RDF: it sends query and
//! update text and hands back the bytes of the answer, which `kb` parses. Every request
//! has a timeout (30 s, or `ASMKB_STORE_TIMEOUT` seconds); a connection failure, a
//! timeout or a 5xx status is retried with backoff (the updates sent are an episode's
//! `INSERT DATA` of IRIs only, or a graph's `DROP` then `INSERT DATA` in one request, so
//! a retry cannot duplicate anything). Credentials come from `ASMKB_STORE_USER` / `ASMKB_STORE_PASSWORD`, else
//! from a netrc-style file (`ASMKB_NETRC`, else `~/.netrc`); a URL with a password in
//! it is refused, and every URL shown in a message has its user information removed.
//!
//! Errors are [`Diagnostic`]s naming the URL and, when there is one, the HTTP status:
//! code `io` (exit 4) when the store is unreachable, times out, fails (5xx) or answers
//! something that is not what was asked; `store-auth` (exit 1) for 401 and 403;
//! `store-request` (exit 1) for another 4xx.

pub mod kb;

use std::io::Read;
use std::time::Duration;

use crate::diag::Diagnostic;

/// How long one request may take, connection included.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(30);
/// Attempts of one request (the first and its retries).
pub const DEFAULT_ATTEMPTS: u32 = 3;
/// The largest answer read (bytes).
pub const DEFAULT_MAX_ANSWER: u64 = 256 * 1024 * 1024;

/// `url` with its user information (`user:password@`) removed, for messages.
pub fn redact(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let end = rest.find(['/', '?', '#']).unwrap_or(rest.len());
    let (authority, path) = rest.split_at(end);
    match authority.rsplit_once('@') {
        Some((_, host)) => format!("{scheme}://{host}{path}"),
        None => url.to_string(),
    }
}

/// The host (without port) of an `http://` URL.
fn host_of(url: &str) -> &str {
    let rest = url.split_once("://").map(|x| x.1).unwrap_or(url);
    let end = rest.find(['/', '?', '#']).unwrap_or(rest.len());
    let authority = &rest[..end];
    let authority = authority.rsplit_once('@').map(|x| x.1).unwrap_or(authority);
    if let Some(v6) = authority.strip_prefix('[') {
        return v6.split(']').next().unwrap_or(v6);
    }
    authority.split(':').next().unwrap_or(authority)
}

/// One SPARQL endpoint: its URL and the credentials found for it.
#[derive(Clone)]
pub struct Endpoint {
    url: String,
    shown: String,
    auth: Option<String>,
    timeout: Duration,
    attempts: u32,
    max_answer: u64,
}

impl std::fmt::Debug for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // never the credentials
        f.debug_struct("Endpoint")
            .field("url", &self.shown)
            .field("auth", &self.auth.is_some())
            .finish()
    }
}

impl Endpoint {
    /// Checks `url` (given with `flag`) and finds its credentials.
    pub fn new(url: &str, flag: &str) -> Result<Endpoint, Diagnostic> {
        let shown = redact(url);
        let bad = |msg: String| {
            Diagnostic::error("usage", format!("{flag} {shown}: {msg}"))
                .hint("give the endpoint's http:// URL, e.g. http://127.0.0.1:7878/query")
        };
        let trimmed = url.trim();
        if trimmed != url || url.chars().any(|c| c.is_control() || c == ' ') {
            return Err(bad("the URL holds spaces or control characters".into()));
        }
        if url.starts_with("https://") {
            return Err(Diagnostic::error(
                "usage",
                format!("{flag} {shown}: asmkb is built without TLS"),
            )
            .hint("reach the store over http:// (loopback, or a TLS-terminating proxy)"));
        }
        let Some(rest) = url.strip_prefix("http://") else {
            return Err(bad("not an http:// URL".into()));
        };
        let end = rest.find(['/', '?', '#']).unwrap_or(rest.len());
        let authority = &rest[..end];
        if let Some((user_info, _)) = authority.rsplit_once('@')
            && user_info.contains(':')
        {
            return Err(Diagnostic::error(
                "usage",
                format!("{flag} {shown}: the URL holds a password"),
            )
            .hint("never put credentials on the command line: set ASMKB_STORE_USER and ASMKB_STORE_PASSWORD, or a `machine HOST login USER password PASS` line in ~/.netrc (or the file ASMKB_NETRC names)"));
        }
        if host_of(url).is_empty() {
            return Err(bad("the URL names no host".into()));
        }
        // `ASMKB_STORE_TIMEOUT`: seconds per request (a slow store, or a test)
        let timeout = std::env::var("ASMKB_STORE_TIMEOUT")
            .ok()
            .and_then(|v| v.trim().parse::<f64>().ok())
            .filter(|s| s.is_finite() && *s > 0.0 && *s <= 86_400.0)
            .map(Duration::from_secs_f64)
            .unwrap_or(DEFAULT_TIMEOUT);
        Ok(Endpoint {
            url: url.to_string(),
            shown,
            auth: credentials(url),
            timeout,
            attempts: DEFAULT_ATTEMPTS,
            max_answer: DEFAULT_MAX_ANSWER,
        })
    }

    /// This endpoint with another timeout per request and number of attempts.
    pub fn with_limits(mut self, timeout: Duration, attempts: u32) -> Endpoint {
        self.timeout = timeout;
        self.attempts = attempts.max(1);
        self
    }

    /// The URL as messages show it (no user information).
    pub fn shown(&self) -> &str {
        &self.shown
    }

    /// The update endpoint this query endpoint implies: the URL with a final `/query`
    /// replaced by `/update`.
    pub fn default_update(&self) -> Option<Endpoint> {
        let base = self.url.strip_suffix("/query")?;
        let mut e = self.clone();
        e.url = format!("{base}/update");
        e.shown = redact(&e.url);
        Some(e)
    }

    /// Runs a SELECT or ASK query; the SPARQL results JSON answer.
    pub fn select(&self, query: &str) -> Result<serde_json::Value, Diagnostic> {
        let (ct, body) = self.post(
            "application/sparql-query",
            "application/sparql-results+json",
            query,
        )?;
        if !ct.contains("json") {
            return Err(self.garbage(&format!(
                "answered `{ct}`, not SPARQL results JSON (is this a SPARQL query endpoint?)"
            )));
        }
        let v: serde_json::Value = serde_json::from_slice(&body)
            .map_err(|e| self.garbage(&format!("answered JSON that does not parse: {e}")))?;
        if v.get("results").is_none() && v.get("boolean").is_none() {
            return Err(self.garbage("answered JSON that is not SPARQL results"));
        }
        Ok(v)
    }

    /// The rows of a SELECT, each variable's value as text (IRIs and literals alike;
    /// an unbound variable is absent).
    pub fn select_rows(
        &self,
        query: &str,
    ) -> Result<Vec<std::collections::BTreeMap<String, String>>, Diagnostic> {
        let v = self.select(query)?;
        let Some(rows) = v.pointer("/results/bindings").and_then(|b| b.as_array()) else {
            return Err(self.garbage("answered SPARQL JSON without results.bindings"));
        };
        let mut out = Vec::new();
        for row in rows {
            let Some(obj) = row.as_object() else {
                return Err(self.garbage("answered a binding that is not an object"));
            };
            let mut m = std::collections::BTreeMap::new();
            for (k, t) in obj {
                if let Some(value) = t.get("value").and_then(|x| x.as_str()) {
                    m.insert(k.clone(), value.to_string());
                }
            }
            out.push(m);
        }
        Ok(out)
    }

    /// Runs a CONSTRUCT query; the N-Triples answer, unparsed.
    pub fn construct(&self, query: &str) -> Result<Vec<u8>, Diagnostic> {
        let (ct, body) = self.post("application/sparql-query", "application/n-triples", query)?;
        if !(ct.contains("n-triples") || ct.starts_with("text/plain")) {
            return Err(self.garbage(&format!(
                "answered `{ct}`, not N-Triples (is this a SPARQL query endpoint?)"
            )));
        }
        Ok(body)
    }

    /// Runs a SPARQL 1.1 Update (this must be an update endpoint).
    pub fn update(&self, update: &str) -> Result<(), Diagnostic> {
        self.post("application/sparql-update", "*/*", update)
            .map(|_| ())
    }

    /// The names of the endpoint's named graphs, sorted.
    pub fn graphs(&self) -> Result<Vec<String>, Diagnostic> {
        let rows = self.select_rows("SELECT DISTINCT ?g WHERE { GRAPH ?g { ?s ?p ?o } }")?;
        let mut gs: Vec<String> = rows.into_iter().filter_map(|mut r| r.remove("g")).collect();
        gs.sort();
        gs.dedup();
        Ok(gs)
    }

    fn garbage(&self, what: &str) -> Diagnostic {
        Diagnostic::error("io", format!("the store at {} {what}", self.shown))
            .hint("check the URL: --kb-endpoint and --record-to take the SPARQL query endpoint (e.g. http://HOST:PORT/query), --update-endpoint the update one")
    }

    /// POSTs `body`; (content type, body) of a 2xx answer, after the retries.
    fn post(
        &self,
        content_type: &str,
        accept: &str,
        body: &str,
    ) -> Result<(String, Vec<u8>), Diagnostic> {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(self.timeout))
            .http_status_as_error(false)
            .max_redirects(0)
            .build()
            .into();
        let mut last = None;
        for attempt in 0..self.attempts {
            if attempt > 0 {
                std::thread::sleep(Duration::from_millis(200 << (attempt - 1).min(5)));
            }
            let mut req = agent
                .post(&self.url)
                .header("Content-Type", format!("{content_type}; charset=utf-8"))
                .header("Accept", accept)
                .header("User-Agent", concat!("asmkb/", env!("CARGO_PKG_VERSION")));
            if let Some(a) = &self.auth {
                req = req.header("Authorization", a);
            }
            match req.send(body.as_bytes()) {
                Err(e) => {
                    let e = redact_error(&e.to_string());
                    last = Some(
                        Diagnostic::error(
                            "io",
                            format!("cannot reach the store at {}: {e}", self.shown),
                        )
                        .hint(format!(
                            "is the store running? (tried {} time(s), {:.0} s timeout each)",
                            attempt + 1,
                            self.timeout.as_secs_f64()
                        )),
                    );
                }
                Ok(mut resp) => {
                    let status = resp.status().as_u16();
                    let ct = resp
                        .headers()
                        .get("content-type")
                        .and_then(|v| v.to_str().ok())
                        .unwrap_or("")
                        .to_ascii_lowercase();
                    let mut bytes = Vec::new();
                    let read = resp
                        .body_mut()
                        .as_reader()
                        .take(self.max_answer + 1)
                        .read_to_end(&mut bytes);
                    if let Err(e) = read {
                        last = Some(Diagnostic::error(
                            "io",
                            format!(
                                "the store at {} broke off its answer: {}",
                                self.shown,
                                redact_error(&e.to_string())
                            ),
                        ));
                        continue;
                    }
                    if bytes.len() as u64 > self.max_answer {
                        return Err(
                            self.garbage(&format!("answered more than {} bytes", self.max_answer))
                        );
                    }
                    if (200..300).contains(&status) {
                        return Ok((ct, bytes));
                    }
                    let text = String::from_utf8_lossy(&bytes);
                    let excerpt: String = text.trim().chars().take(300).collect();
                    let excerpt = crate::diag::escape(&excerpt);
                    let d = match status {
                        401 | 403 => Diagnostic::error(
                            "store-auth",
                            format!("the store at {} refused the request: HTTP {status}", self.shown),
                        )
                        .hint(if self.auth.is_some() {
                            "the credentials of ASMKB_STORE_USER / ASMKB_STORE_PASSWORD (or the netrc file) were refused; check them"
                        } else {
                            "it needs credentials: set ASMKB_STORE_USER and ASMKB_STORE_PASSWORD, or a `machine HOST login USER password PASS` line in ~/.netrc (or ASMKB_NETRC)"
                        }),
                        500..=599 => {
                            last = Some(
                                Diagnostic::error(
                                    "io",
                                    format!(
                                        "the store at {} failed: HTTP {status}: {excerpt}",
                                        self.shown
                                    ),
                                )
                                .hint(format!("tried {} time(s); look at the store's log", attempt + 1)),
                            );
                            continue;
                        }
                        _ => Diagnostic::error(
                            "store-request",
                            format!(
                                "the store at {} rejected the request: HTTP {status}: {excerpt}",
                                self.shown
                            ),
                        )
                        .hint("check the URL (query and update endpoints differ: see --update-endpoint) and the graph IRIs"),
                    };
                    return Err(d);
                }
            }
        }
        Err(last.unwrap_or_else(|| self.garbage("gave no answer")))
    }
}

/// An HTTP error's text without any user information of a URL it quotes.
fn redact_error(text: &str) -> String {
    text.split(' ')
        .map(|w| {
            if w.contains("://") {
                redact(w)
            } else {
                w.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The `Authorization` header for `url`: `ASMKB_STORE_USER` and `ASMKB_STORE_PASSWORD`,
/// else the netrc file's entry for the URL's host (or its `default`).
fn credentials(url: &str) -> Option<String> {
    let basic = |u: &str, p: &str| format!("Basic {}", base64(format!("{u}:{p}").as_bytes()));
    if let Ok(user) = std::env::var("ASMKB_STORE_USER") {
        let pass = std::env::var("ASMKB_STORE_PASSWORD").unwrap_or_default();
        return Some(basic(&user, &pass));
    }
    let file = std::env::var_os("ASMKB_NETRC")
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| std::path::Path::new(&h).join(".netrc")))?;
    let text = crate::fsio::read_bounded(&file, 1 << 20).ok()?;
    let (user, pass) = netrc_entry(&String::from_utf8_lossy(&text), host_of(url))?;
    Some(basic(&user, &pass))
}

/// Standard base64 with padding (the Basic authentication token).
fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(A[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// The login and password of `host` (or of `default`) in a netrc text.
pub fn netrc_entry(text: &str, host: &str) -> Option<(String, String)> {
    let words: Vec<&str> = text.split_whitespace().collect();
    let (mut found, mut fallback) = (None, None);
    let mut i = 0;
    while i < words.len() {
        let (machine, start) = match words[i] {
            "machine" if i + 1 < words.len() => (Some(words[i + 1]), i + 2),
            "default" => (None, i + 1),
            _ => {
                i += 1;
                continue;
            }
        };
        let (mut login, mut password) = (None, None);
        let mut j = start;
        while j + 1 < words.len() && !matches!(words[j], "machine" | "default") {
            match words[j] {
                "login" => login = Some(words[j + 1].to_string()),
                "password" => password = Some(words[j + 1].to_string()),
                _ => {}
            }
            j += 2;
        }
        if let Some(l) = login {
            let entry = (l, password.unwrap_or_default());
            match machine {
                Some(m) if m == host && found.is_none() => found = Some(entry),
                None if fallback.is_none() => fallback = Some(entry),
                _ => {}
            }
        }
        i = j.max(i + 1);
    }
    found.or(fallback)
}

/// `text` as a SPARQL IRI reference, if it can be one (no spaces, quotes or angle
/// brackets).
pub fn iri_ref(text: &str) -> Option<String> {
    let ok = !text.is_empty()
        && text.contains(':')
        && !text
            .chars()
            .any(|c| c.is_whitespace() || c.is_control() || "<>\"{}|^`\\".contains(c));
    ok.then(|| format!("<{text}>"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn redacts_user_info() {
        assert_eq!(redact("http://u:p@h:1/query"), "http://h:1/query");
        assert_eq!(redact("http://h:1/q@x"), "http://h:1/q@x");
        assert_eq!(host_of("http://u@[::1]:8/x"), "::1");
        assert_eq!(host_of("http://localhost:7878/query"), "localhost");
        let e = Endpoint::new("http://u:secret@h/query", "--kb-endpoint").unwrap_err();
        assert!(!e.to_string().contains("secret"), "{e}");
    }

    #[test]
    fn base64_token() {
        assert_eq!(base64(b"user:pass"), "dXNlcjpwYXNz");
        assert_eq!(base64(b"ab"), "YWI=");
        assert_eq!(base64(b"a"), "YQ==");
    }

    #[test]
    fn netrc() {
        let t = "machine a login x password y\ndefault login d password e\n";
        assert_eq!(netrc_entry(t, "a"), Some(("x".into(), "y".into())));
        assert_eq!(netrc_entry(t, "b"), Some(("d".into(), "e".into())));
        assert_eq!(netrc_entry("machine a login x", "b"), None);
    }

    #[test]
    fn update_url() {
        let e = Endpoint::new("http://h:1/query", "--kb-endpoint").unwrap();
        assert_eq!(e.default_update().unwrap().shown(), "http://h:1/update");
        let f = Endpoint::new("http://h:1/sparql", "--kb-endpoint").unwrap();
        assert!(f.default_update().is_none());
    }
}
