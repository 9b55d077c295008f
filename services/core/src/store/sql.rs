//! The two databases a store lives in, behind one statement interface: SQLite (embedded, a
//! one-host lab) and PostgreSQL (one store shared by a lab's services). The store's statements
//! are written once, in SQL both accept, with SQLite's `?N` parameters (PostgreSQL gets `$N`);
//! where the dialects differ the store asks [`Session::postgres`].

use super::StoreError;
use std::collections::HashMap;

/// A statement's argument.
#[derive(Debug, Clone, Copy)]
pub(super) enum Arg<'a> {
    Null,
    Int(i64),
    Real(f64),
    Text(&'a str),
    Blob(&'a [u8]),
}

macro_rules! args {
    ($($arg:expr),* $(,)?) => { &[$($crate::store::sql::Arg::from($arg)),*] };
}
pub(super) use args;

macro_rules! int_args {
    ($($t:ty),*) => {$(
        impl From<$t> for Arg<'_> {
            fn from(value: $t) -> Self {
                Arg::Int(value as i64)
            }
        }
    )*};
}
int_args!(i32, i64, u32, usize);

impl From<u64> for Arg<'_> {
    /// Sequence numbers and times; a value past `i64::MAX` is given as the largest one.
    fn from(value: u64) -> Self {
        Arg::Int(i64::try_from(value).unwrap_or(i64::MAX))
    }
}

impl From<bool> for Arg<'_> {
    fn from(value: bool) -> Self {
        Arg::Int(value as i64)
    }
}

impl From<f64> for Arg<'_> {
    fn from(value: f64) -> Self {
        Arg::Real(value)
    }
}

impl<'a> From<&'a str> for Arg<'a> {
    fn from(value: &'a str) -> Self {
        Arg::Text(value)
    }
}

impl<'a> From<&'a String> for Arg<'a> {
    fn from(value: &'a String) -> Self {
        Arg::Text(value)
    }
}

impl<'a> From<&'a [u8]> for Arg<'a> {
    fn from(value: &'a [u8]) -> Self {
        Arg::Blob(value)
    }
}

impl<'a> From<&'a Vec<u8>> for Arg<'a> {
    fn from(value: &'a Vec<u8>) -> Self {
        Arg::Blob(value)
    }
}

impl<'a, T: Into<Arg<'a>>> From<Option<T>> for Arg<'a> {
    fn from(value: Option<T>) -> Self {
        value.map_or(Arg::Null, Into::into)
    }
}

impl rusqlite::ToSql for Arg<'_> {
    fn to_sql(&self) -> rusqlite::Result<rusqlite::types::ToSqlOutput<'_>> {
        use rusqlite::types::{ToSqlOutput, Value, ValueRef};
        Ok(match *self {
            Arg::Null => ToSqlOutput::Owned(Value::Null),
            Arg::Int(v) => ToSqlOutput::Owned(Value::Integer(v)),
            Arg::Real(v) => ToSqlOutput::Owned(Value::Real(v)),
            Arg::Text(v) => ToSqlOutput::Borrowed(ValueRef::Text(v.as_bytes())),
            Arg::Blob(v) => ToSqlOutput::Borrowed(ValueRef::Blob(v)),
        })
    }
}

/// PostgreSQL types its parameters from the statement: an integer goes as whatever integer (or
/// boolean) the statement wants there.
impl postgres::types::ToSql for Arg<'_> {
    fn to_sql(
        &self,
        ty: &postgres::types::Type,
        out: &mut bytes::BytesMut,
    ) -> Result<postgres::types::IsNull, Box<dyn std::error::Error + Sync + Send>> {
        use postgres::types::Type;
        match *self {
            Arg::Null => Ok(postgres::types::IsNull::Yes),
            Arg::Int(v) => match *ty {
                Type::INT8 => v.to_sql(ty, out),
                Type::INT4 => i32::try_from(v)?.to_sql(ty, out),
                Type::INT2 => i16::try_from(v)?.to_sql(ty, out),
                Type::BOOL => (v != 0).to_sql(ty, out),
                Type::FLOAT8 => (v as f64).to_sql(ty, out),
                _ => Err(format!("an integer given for a parameter of type {ty}").into()),
            },
            Arg::Real(v) => v.to_sql(ty, out),
            Arg::Text(v) => v.to_sql(ty, out),
            Arg::Blob(v) => v.to_sql(ty, out),
        }
    }

    fn accepts(_: &postgres::types::Type) -> bool {
        true
    }

    postgres::types::to_sql_checked!();
}

/// A value read back.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Value {
    Null,
    Int(i64),
    Real(f64),
    Text(String),
    Blob(Vec<u8>),
}

/// One row of an answer.
#[derive(Debug)]
pub(super) struct Row(Vec<Value>);

impl Row {
    /// Column `index` as a `T`.
    pub(super) fn get<T: FromValue>(&self, index: usize) -> Result<T, StoreError> {
        let value = self.0.get(index).ok_or_else(|| StoreError::Corrupt(format!("no column {index}")))?;
        T::from_value(value).ok_or_else(|| {
            StoreError::Corrupt(format!("column {index} holds {value:?}, not a {}", std::any::type_name::<T>()))
        })
    }

    /// Take column `index`'s bytes out of the row.
    pub(super) fn take_blob(&mut self, index: usize) -> Result<Vec<u8>, StoreError> {
        match self.0.get_mut(index).map(|v| std::mem::replace(v, Value::Null)) {
            Some(Value::Blob(bytes)) => Ok(bytes),
            other => Err(StoreError::Corrupt(format!("column {index} holds {other:?}, not bytes"))),
        }
    }
}

/// Read from a [`Value`].
pub(super) trait FromValue: Sized {
    fn from_value(value: &Value) -> Option<Self>;
}

impl FromValue for i64 {
    fn from_value(value: &Value) -> Option<Self> {
        match *value {
            Value::Int(v) => Some(v),
            _ => None,
        }
    }
}

macro_rules! int_values {
    ($($t:ty),*) => {$(
        impl FromValue for $t {
            fn from_value(value: &Value) -> Option<Self> {
                i64::from_value(value).and_then(|v| <$t>::try_from(v).ok())
            }
        }
    )*};
}
int_values!(i32, u32, u64, usize);

impl FromValue for bool {
    fn from_value(value: &Value) -> Option<Self> {
        i64::from_value(value).map(|v| v != 0)
    }
}

impl FromValue for f64 {
    fn from_value(value: &Value) -> Option<Self> {
        match *value {
            Value::Real(v) => Some(v),
            Value::Int(v) => Some(v as f64),
            _ => None,
        }
    }
}

impl FromValue for String {
    fn from_value(value: &Value) -> Option<Self> {
        match value {
            Value::Text(v) => Some(v.clone()),
            _ => None,
        }
    }
}

impl FromValue for Vec<u8> {
    fn from_value(value: &Value) -> Option<Self> {
        match value {
            Value::Blob(v) => Some(v.clone()),
            _ => None,
        }
    }
}

impl<T: FromValue> FromValue for Option<T> {
    fn from_value(value: &Value) -> Option<Self> {
        match value {
            Value::Null => Some(None),
            value => T::from_value(value).map(Some),
        }
    }
}

/// A store's database connection.
#[allow(clippy::large_enum_variant, reason = "one per store, made once and never moved")]
pub(super) enum Connection {
    Sqlite(rusqlite::Connection),
    Postgres {
        client: postgres::Client,
        /// Statements prepared on this connection, by their text: a statement is parsed once.
        prepared: HashMap<String, postgres::Statement>,
        /// A statement met the connection's loss: the next one connects again.
        lost: bool,
    },
}

/// Statements kept prepared per connection; the store's statements are a fixed set, far fewer.
const PREPARED: usize = 256;

/// Statements run on a connection, inside a transaction or not.
pub(super) enum Session<'c, 't> {
    Sqlite(&'c rusqlite::Connection),
    Postgres { client: PgClient<'c, 't>, prepared: &'c mut HashMap<String, postgres::Statement> },
}

pub(super) enum PgClient<'c, 't> {
    Plain(&'c mut postgres::Client),
    Transaction(&'c mut postgres::Transaction<'t>),
}

impl Connection {
    /// Run `work` on the connection, outside a transaction (each statement commits alone).
    pub(super) fn session<T>(
        &mut self,
        work: impl FnOnce(&mut Session<'_, '_>) -> Result<T, StoreError>,
    ) -> Result<T, StoreError> {
        match self {
            Connection::Sqlite(db) => work(&mut Session::Sqlite(db)),
            Connection::Postgres { client, prepared, .. } => {
                work(&mut Session::Postgres { client: PgClient::Plain(client), prepared })
            }
        }
    }

    /// Run `work` in one transaction: committed if it returns `Ok`, rolled back otherwise.
    pub(super) fn transaction<T>(
        &mut self,
        work: impl FnOnce(&mut Session<'_, '_>) -> Result<T, StoreError>,
    ) -> Result<T, StoreError> {
        match self {
            Connection::Sqlite(db) => {
                // Writing from the start: a transaction that began reading and then writes could
                // not wait for another connection's writer (SQLite would answer "busy" at once).
                let tx = db.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
                let out = work(&mut Session::Sqlite(&tx))?;
                tx.commit()?;
                Ok(out)
            }
            Connection::Postgres { client, prepared, .. } => {
                let mut tx = client.transaction()?;
                let out = work(&mut Session::Postgres { client: PgClient::Transaction(&mut tx), prepared })?;
                tx.commit()?;
                Ok(out)
            }
        }
    }

    /// Remember a PostgreSQL connection lost under `outcome`: the server went away, closed the
    /// connection (a restart, an administrator), or the network failed.
    pub(super) fn note_loss<T>(&mut self, outcome: &Result<T, StoreError>) {
        if let (Connection::Postgres { lost, .. }, Err(StoreError::Postgres(error))) = (self, outcome) {
            let class = error.code().map(|code| &code.code()[..2]);
            let io =
                std::error::Error::source(error).is_some_and(<dyn std::error::Error + 'static>::is::<std::io::Error>);
            // A closed connection, an I/O error, a connection exception (08) or an operator's
            // intervention (57); not a statement's own fault.
            *lost |= error.is_closed() || io || matches!(class, Some("08" | "57"));
        }
    }
}

/// SQLite's `?N` parameters as PostgreSQL's `$N` (the store's statements have no `?` in text).
fn numbered(sql: &str) -> String {
    sql.replace('?', "$")
}

impl Session<'_, '_> {
    /// The store is PostgreSQL's, where a few statements differ.
    pub(super) fn postgres(&self) -> bool {
        matches!(self, Session::Postgres { .. })
    }

    fn statement(&mut self, sql: &str) -> Result<postgres::Statement, StoreError> {
        let Session::Postgres { client, prepared } = self else { unreachable!("only PostgreSQL's statements") };
        if let Some(statement) = prepared.get(sql) {
            return Ok(statement.clone());
        }
        let statement = match client {
            PgClient::Plain(c) => c.prepare(&numbered(sql))?,
            PgClient::Transaction(t) => t.prepare(&numbered(sql))?,
        };
        if prepared.len() >= PREPARED {
            prepared.clear();
        }
        prepared.insert(sql.to_string(), statement.clone());
        Ok(statement)
    }

    /// Run a statement; the number of rows it changed.
    pub(super) fn execute(&mut self, sql: &str, args: &[Arg<'_>]) -> Result<u64, StoreError> {
        match self {
            Session::Sqlite(db) => Ok(db.prepare_cached(sql)?.execute(rusqlite::params_from_iter(args.iter()))? as u64),
            Session::Postgres { .. } => {
                let statement = self.statement(sql)?;
                let args = pg_args(args);
                let Session::Postgres { client, .. } = self else { unreachable!() };
                Ok(match client {
                    PgClient::Plain(c) => c.execute(&statement, &args)?,
                    PgClient::Transaction(t) => t.execute(&statement, &args)?,
                })
            }
        }
    }

    /// Every row of a query.
    pub(super) fn query(&mut self, sql: &str, args: &[Arg<'_>]) -> Result<Vec<Row>, StoreError> {
        match self {
            Session::Sqlite(db) => {
                let mut statement = db.prepare_cached(sql)?;
                let width = statement.column_count();
                let mut rows = statement.query(rusqlite::params_from_iter(args.iter()))?;
                let mut out = Vec::new();
                while let Some(row) = rows.next()? {
                    out.push(Row((0..width).map(|i| row.get_ref(i).map(sqlite_value)).collect::<Result<_, _>>()?));
                }
                Ok(out)
            }
            Session::Postgres { .. } => {
                let statement = self.statement(sql)?;
                let args = pg_args(args);
                let Session::Postgres { client, .. } = self else { unreachable!() };
                let rows = match client {
                    PgClient::Plain(c) => c.query(&statement, &args)?,
                    PgClient::Transaction(t) => t.query(&statement, &args)?,
                };
                rows.iter().map(pg_row).collect()
            }
        }
    }

    /// The first row of a query, if any.
    pub(super) fn query_opt(&mut self, sql: &str, args: &[Arg<'_>]) -> Result<Option<Row>, StoreError> {
        Ok(self.query(sql, args)?.into_iter().next())
    }

    /// The first row of a query that always has one (an aggregate).
    pub(super) fn query_one(&mut self, sql: &str, args: &[Arg<'_>]) -> Result<Row, StoreError> {
        self.query_opt(sql, args)?.ok_or_else(|| StoreError::Corrupt(format!("no row for {sql:?}")))
    }
}

fn pg_args<'a>(args: &'a [Arg<'a>]) -> Vec<&'a (dyn postgres::types::ToSql + Sync)> {
    args.iter().map(|a| a as &(dyn postgres::types::ToSql + Sync)).collect()
}

fn sqlite_value(value: rusqlite::types::ValueRef<'_>) -> Value {
    use rusqlite::types::ValueRef;
    match value {
        ValueRef::Null => Value::Null,
        ValueRef::Integer(v) => Value::Int(v),
        ValueRef::Real(v) => Value::Real(v),
        ValueRef::Text(v) => Value::Text(String::from_utf8_lossy(v).into_owned()),
        ValueRef::Blob(v) => Value::Blob(v.to_vec()),
    }
}

fn pg_row(row: &postgres::Row) -> Result<Row, StoreError> {
    use postgres::types::Type;
    let values = row.columns().iter().enumerate().map(|(i, column)| {
        let ty = column.type_();
        Ok(match *ty {
            Type::INT8 => row.try_get::<_, Option<i64>>(i)?.map(Value::Int),
            Type::INT4 => row.try_get::<_, Option<i32>>(i)?.map(|v| Value::Int(v.into())),
            Type::INT2 => row.try_get::<_, Option<i16>>(i)?.map(|v| Value::Int(v.into())),
            Type::BOOL => row.try_get::<_, Option<bool>>(i)?.map(|v| Value::Int(v.into())),
            Type::FLOAT8 => row.try_get::<_, Option<f64>>(i)?.map(Value::Real),
            Type::FLOAT4 => row.try_get::<_, Option<f32>>(i)?.map(|v| Value::Real(v.into())),
            Type::TEXT | Type::VARCHAR | Type::NAME | Type::BPCHAR => {
                row.try_get::<_, Option<String>>(i)?.map(Value::Text)
            }
            Type::BYTEA => row.try_get::<_, Option<Vec<u8>>>(i)?.map(Value::Blob),
            _ => {
                return Err(StoreError::Corrupt(format!(
                    "column {} has type {ty}, which the store does not read",
                    column.name()
                )))
            }
        }
        .unwrap_or(Value::Null))
    });
    Ok(Row(values.collect::<Result<_, StoreError>>()?))
}
