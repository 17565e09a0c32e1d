#!/usr/bin/env bash
# Start a PostgreSQL server on the loopback interface for the Optuna storage test, and print its URL.
set -euo pipefail
if ! command -v pg_ctlcluster >/dev/null; then
  apt-get update -qq >&2
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >&2
fi
version=$(ls /usr/lib/postgresql | sort -n | tail -n 1)
pg_lsclusters -h | grep -q "^$version main" || pg_createcluster "$version" main >&2
# listen_addresses defaults to localhost: the server is reachable on 127.0.0.1 only.
pg_ctlcluster "$version" main start >&2 || pg_ctlcluster "$version" main status >&2
for _ in $(seq 30); do pg_isready -q -h 127.0.0.1 && break; sleep 1; done
psql_su() { su postgres -c "psql -q -v ON_ERROR_STOP=1 -tAc \"$1\""; }
[ "$(psql_su "SELECT 1 FROM pg_roles WHERE rolname='sb3'")" = 1 ] || psql_su "CREATE ROLE sb3 LOGIN PASSWORD 'sb3'"
[ "$(psql_su "SELECT 1 FROM pg_database WHERE datname='sb3_optuna'")" = 1 ] || psql_su "CREATE DATABASE sb3_optuna OWNER sb3"
# The form a user types: make_storage picks the installed driver (SQLAlchemy 2.1 maps it to psycopg 3 alone).
echo "postgresql://sb3:sb3@127.0.0.1:5432/sb3_optuna"
