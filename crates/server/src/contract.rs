//! The OpenAPI document as a contract the server checks on itself: every response it sends
//! from an API route is looked up by (method, route template, status) among the responses the
//! served document declares for that operation. A response the document does not declare is
//! counted in `tdsearch_http_undocumented_responses_total{method,route,status}` and logged,
//! so drift between the code and the document shows in `/metrics` (the end-to-end tests fail
//! on any) instead of in a client.

use std::collections::{HashMap, HashSet};

use utoipa::openapi::path::Operation;
use utoipa::openapi::OpenApi;

/// The declared statuses of every operation of a document, by path and method.
#[derive(Debug, Default)]
pub(crate) struct Contract {
    /// path -> METHOD -> declared statuses. A path outside it (the web page) is not checked.
    operations: HashMap<String, HashMap<&'static str, HashSet<u16>>>,
    base_path: String,
}

impl Contract {
    /// The contract of `doc`, served under `base_path` (`""` or `/prefix`).
    pub(crate) fn new(doc: &OpenApi, base_path: &str) -> Self {
        let mut operations = HashMap::new();
        for (path, item) in &doc.paths.paths {
            let ops: [(&'static str, &Option<Operation>); 5] = [
                ("GET", &item.get),
                ("POST", &item.post),
                ("PUT", &item.put),
                ("PATCH", &item.patch),
                ("DELETE", &item.delete),
            ];
            let methods: HashMap<&'static str, HashSet<u16>> = ops
                .into_iter()
                .filter_map(|(method, op)| {
                    let statuses = op.as_ref()?.responses.responses.keys();
                    Some((method, statuses.filter_map(|s| s.parse().ok()).collect()))
                })
                .collect();
            operations.insert(path.clone(), methods);
        }
        Contract { operations, base_path: base_path.to_string() }
    }

    /// Whether the document has an operation for `method` on the matched `route` (with the
    /// base path); `false` for a method the route does not serve (it gets 405).
    pub(crate) fn has_operation(&self, method: &str, route: &str) -> bool {
        let route = route.strip_prefix(self.base_path.as_str()).unwrap_or(route);
        let method = if method == "HEAD" { "GET" } else { method };
        self.operations.get(route).is_some_and(|m| m.contains_key(method))
    }

    /// The `Allow` header of a 405 when the document describes `route` (with the base path)
    /// but not `method` on it; `None` when the method is served or the route is not the
    /// document's.
    pub(crate) fn allow_if_unserved(&self, method: &str, route: &str) -> Option<String> {
        let r = route.strip_prefix(self.base_path.as_str()).unwrap_or(route);
        let methods = self.operations.get(r)?;
        if self.has_operation(method, route) {
            return None;
        }
        let mut allow: Vec<&str> = methods.keys().copied().collect();
        if methods.contains_key("GET") {
            allow.push("HEAD");
        }
        allow.sort_unstable();
        Some(allow.join(", "))
    }

    /// Whether the document declares `status` for `method` on the matched `route` (with the
    /// base path). Routes the document does not describe are not its business (`true`); a
    /// method it does not describe on a described route must get 405 Method Not Allowed.
    /// No allocation: it runs for every response.
    pub(crate) fn declares(&self, method: &str, route: &str, status: u16) -> bool {
        let route = route.strip_prefix(self.base_path.as_str()).unwrap_or(route);
        let Some(methods) = self.operations.get(route) else { return true };
        // axum answers HEAD with the GET handler.
        let method = if method == "HEAD" { "GET" } else { method };
        match methods.get(method) {
            Some(statuses) => statuses.contains(&status),
            None => status == 405,
        }
    }
}

/// Middleware: a method the matched route does not serve answers 405 with `Allow` at once,
/// before a layer judges the request's headers or body (the HTTP fuzz target found `DELETE
/// /v1/openapi.json` with a `Content-Encoding` answered 415 by the decompression layer).
pub(crate) async fn reject_unserved_methods(
    axum::extract::State(contract): axum::extract::State<std::sync::Arc<Contract>>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse as _;
    let allow = req
        .extensions()
        .get::<axum::extract::MatchedPath>()
        .and_then(|p| contract.allow_if_unserved(req.method().as_str(), p.as_str()));
    match allow.and_then(|a| axum::http::HeaderValue::from_str(&a).ok()) {
        Some(allow) => {
            let status = axum::http::StatusCode::METHOD_NOT_ALLOWED;
            let mut r = crate::error::ApiError::from_status(status).into_response();
            *r.status_mut() = status;
            r.headers_mut().insert(axum::http::header::ALLOW, allow);
            r
        }
        None => next.run(req).await,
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
        assert_eq!(c.allow_if_unserved("GET", "/api/v1/openapi.json"), None);
        assert_eq!(c.allow_if_unserved("HEAD", "/api/v1/openapi.json"), None);
        assert_eq!(
            c.allow_if_unserved("DELETE", "/api/v1/openapi.json").as_deref(),
            Some("GET, HEAD")
        );
        assert_eq!(c.allow_if_unserved("DELETE", "/api/not/ours"), None);
        assert!(c.declares("PUT", "/api/v1/shapes", 405), "an undescribed method: 405");
        assert!(c.declares("GET", "/", 200), "the web page is not in the document");
        assert!(c.has_operation("PATCH", "/api/v1/shapes/{id}"));
        assert!(c.has_operation("HEAD", "/api/v1/shapes/{id}"));
        assert!(!c.has_operation("PUT", "/api/v1/shapes"));
    }
}
