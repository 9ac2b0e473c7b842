//! `tdsearch openapi`: the OpenAPI 3.1 document of the HTTP API, as `GET /v1/openapi.json`
//! serves it (without a base path), for client generators and the CI validator
//! (`scripts/ci/openapi_check.sh`).

/// Arguments of `tdsearch openapi` (none).
#[derive(Debug, clap::Args)]
pub(crate) struct Args {}

// By value: `main` dispatches every subcommand as `run(Args)`.
#[allow(clippy::needless_pass_by_value)]
pub(crate) fn run(_args: Args) -> anyhow::Result<()> {
    let doc = tdsearch_server::openapi_document();
    println!("{}", serde_json::to_string_pretty(&doc)?);
    Ok(())
}
