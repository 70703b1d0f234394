//! One way to print a table of results: typed fields, written as CSV (a header, then a
//! row a line) or as one JSON document (`{"rows": [{column: value, ...}], ...}`). Numbers
//! stay numbers until the format writes them: CSV writes Rust's shortest decimal, JSON
//! a JSON number of the same value, and an empty field is empty in CSV and `null` in JSON.

use std::io::Write;

use serde_json::Value as Json;

/// One field of a row.
#[derive(Debug, Clone, PartialEq)]
pub enum Field {
    /// A float (CSV: shortest round-trip decimal; JSON: a number, or its text when not finite).
    F64(f64),
    /// A single-precision float (log-odds): its shortest decimal in both formats.
    F32(f32),
    /// Text (JSON: a string).
    Text(&'static str),
    /// No value (CSV: empty; JSON: `null`).
    Empty,
}

impl Field {
    fn csv(&self) -> String {
        match self {
            Field::F64(x) => x.to_string(),
            Field::F32(x) => x.to_string(),
            Field::Text(s) => (*s).to_owned(),
            Field::Empty => String::new(),
        }
    }

    fn json(&self) -> Json {
        let number = |x: f64, text: String| {
            serde_json::Number::from_f64(x).map_or(Json::String(text), Json::Number)
        };
        match self {
            Field::F64(x) => number(*x, x.to_string()),
            // The decimal a person reads in the CSV, as a JSON number: f32's shortest decimal
            // read as f64 (f64::from(x) would print 0.8500000238418579 for 0.85).
            Field::F32(x) => {
                let text = x.to_string();
                number(text.parse().unwrap_or(f64::NAN), text)
            }
            Field::Text(s) => Json::String((*s).to_owned()),
            Field::Empty => Json::Null,
        }
    }
}

/// Rows under one header, and what a JSON document adds beside the rows.
#[derive(Debug, Clone)]
pub struct Table {
    /// The column names.
    pub header: Vec<&'static str>,
    /// The rows, each as long as the header.
    pub rows: Vec<Vec<Field>>,
    /// A key and value the JSON document holds beside `rows` (box counts, the depth).
    pub extra: Option<(&'static str, Json)>,
}

impl Table {
    /// A table with these columns and no rows yet.
    pub fn new(header: Vec<&'static str>) -> Table {
        Table { header, rows: Vec::new(), extra: None }
    }

    /// The header line and one line a row, comma-separated.
    pub fn write_csv(&self, out: &mut dyn Write) -> std::io::Result<()> {
        writeln!(out, "{}", self.header.join(","))?;
        for r in &self.rows {
            let fields: Vec<String> = r.iter().map(Field::csv).collect();
            writeln!(out, "{}", fields.join(","))?;
        }
        Ok(())
    }

    /// One JSON document on one line: `{"rows": [...]}` plus the extra key.
    pub fn write_json(&self, out: &mut dyn Write) -> std::io::Result<()> {
        let rows: Vec<Json> = self
            .rows
            .iter()
            .map(|r| {
                let obj: serde_json::Map<String, Json> =
                    self.header.iter().zip(r).map(|(h, v)| (h.to_string(), v.json())).collect();
                Json::Object(obj)
            })
            .collect();
        let mut doc = serde_json::Map::new();
        doc.insert("rows".into(), Json::Array(rows));
        if let Some((k, v)) = &self.extra {
            doc.insert(k.to_string(), v.clone());
        }
        writeln!(out, "{}", Json::Object(doc))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Table {
        let mut t = Table::new(vec!["x", "state", "log_odds", "p"]);
        t.rows.push(vec![
            Field::F64(1.0),
            Field::Text("occupied"),
            Field::F32(0.85),
            Field::F64(0.25),
        ]);
        t.rows.push(vec![
            Field::F64(-0.5),
            Field::Text("unknown"),
            Field::Empty,
            Field::F64(f64::INFINITY),
        ]);
        t
    }

    #[test]
    fn csv_writes_shortest_decimals_and_empty_fields() {
        let mut out = Vec::new();
        table().write_csv(&mut out).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "x,state,log_odds,p\n1,occupied,0.85,0.25\n-0.5,unknown,,inf\n"
        );
    }

    #[test]
    fn json_writes_numbers_nulls_and_the_extra_key() {
        let mut t = table();
        t.extra = Some(("depth", serde_json::json!(3)));
        let mut out = Vec::new();
        t.write_json(&mut out).unwrap();
        let doc: Json = serde_json::from_slice(&out).unwrap();
        assert_eq!(doc["rows"][0]["x"], serde_json::json!(1.0));
        assert_eq!(doc["rows"][0]["log_odds"], serde_json::json!(0.85));
        assert_eq!(doc["rows"][1]["log_odds"], Json::Null);
        assert_eq!(doc["rows"][1]["p"], serde_json::json!("inf"));
        assert_eq!(doc["depth"], serde_json::json!(3));
        assert!(out.ends_with(b"}\n") && out.iter().filter(|&&b| b == b'\n').count() == 1);
    }
}
