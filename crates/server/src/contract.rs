//! The OpenAPI document as a contract the server checks on itself: every response it sends
//! from an API route is looked up by (method, route template, status) among the responses the
//! served document declares for that operation. A response the document does not declare is
//! counted in `tdsearch_http_undocumented_responses_total{method,route,status}` and logged,
//! so drift between the code and the document shows in `/metrics` (the end-to-end tests fail
//! on any) instead of in a client.

use std::collections::HashSet;

use utoipa::openapi::path::Operation;
use utoipa::openapi::OpenApi;

/// The declared `(METHOD, route template, status)` triples of a document.
#[derive(Debug, Default)]
pub(crate) struct Contract {
    declared: HashSet<(String, String, u16)>,
    /// Every path of the document (a route outside them, e.g. the web page, is not checked).
    paths: HashSet<String>,
    /// Every `(METHOD, path)` operation of the document.
    operations: HashSet<(String, String)>,
    base_path: String,
}

impl Contract {
    /// The contract of `doc`, served under `base_path` (`""` or `/prefix`).
    pub(crate) fn new(doc: &OpenApi, base_path: &str) -> Self {
        let mut declared = HashSet::new();
        let mut paths = HashSet::new();
        let mut operations = HashSet::new();
        for (path, item) in &doc.paths.paths {
            paths.insert(path.clone());
            let ops: [(&str, &Option<Operation>); 5] = [
                ("GET", &item.get),
                ("POST", &item.post),
                ("PUT", &item.put),
                ("PATCH", &item.patch),
                ("DELETE", &item.delete),
            ];
            for (method, op) in ops {
                let Some(op) = op else { continue };
                operations.insert((method.to_string(), path.clone()));
                for status in op.responses.responses.keys() {
                    if let Ok(code) = status.parse::<u16>() {
                        declared.insert((method.to_string(), path.clone(), code));
                    }
                }
            }
        }
        Contract { declared, paths, operations, base_path: base_path.to_string() }
    }

    /// Whether the document declares `status` for `method` on the matched `route` (with the
    /// base path). Routes the document does not describe are not its business (`true`); a
    /// method it does not describe on a described route must get 405 Method Not Allowed.
    pub(crate) fn declares(&self, method: &str, route: &str, status: u16) -> bool {
        let route = route.strip_prefix(self.base_path.as_str()).unwrap_or(route);
        if !self.paths.contains(route) {
            return true;
        }
        // axum answers HEAD with the GET handler.
        let method = if method == "HEAD" { "GET" } else { method };
        if !self.operations.contains(&(method.to_string(), route.to_string())) {
            return status == 405;
        }
        self.declared.contains(&(method.to_string(), route.to_string(), status))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn declared_statuses_of_the_served_document() {
        let c = Contract::new(&crate::routes::openapi::document(), "/api");
        assert!(c.declares("POST", "/api/v1/shapes", 202));
        assert!(c.declares("GET", "/api/v1/shapes/{id}", 404));
        assert!(c.declares("HEAD", "/api/v1/shapes/{id}", 200));
        assert!(!c.declares("POST", "/api/v1/shapes", 299));
        assert!(!c.declares("PATCH", "/api/v1/shapes", 200));
        assert!(c.declares("PUT", "/api/v1/shapes", 405), "an undescribed method: 405");
        assert!(c.declares("GET", "/", 200), "the web page is not in the document");
    }
}
