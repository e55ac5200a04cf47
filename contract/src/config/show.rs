//! The scenario as TOML with each key's description above it (`rlilc config show`).
//!
//! The descriptions are the fields' doc comments, read through the sections' JSON Schemas
//! (schemars), so the text a user reads is the text the code documents: one place for each
//! key's meaning, bounds and units. The result is still a scenario file: comments aside, it is
//! [`Scenario::to_toml`], and it reads back into the same scenario (a test checks it).

use super::{Fleet, Scenario};
use serde_json::Value as Json;
use std::fmt::Write as _;

/// Width of a description line, `# ` included.
const COMMENT_COLUMNS: usize = 100;

impl Scenario {
    /// [`Scenario::to_toml`] with every section's and key's description as comments above it,
    /// and the `[fleet]` section (absent from a single vehicle's TOML) shown commented out.
    pub fn to_annotated_toml(&self) -> String {
        let schema = schemars::schema_for!(Scenario).to_value();
        let mut out = String::from(
            "# The effective scenario: every key with its value, defaults filled in. Each key's\n\
             # description is above it; a scenario file needs only the keys it changes.\n\n",
        );
        // The schema of the table the lines are in: the root, a section, a sub-table; `Null`
        // inside a `[[fleet.vehicle]]` entry, whose keys are partial scenarios, not fields.
        let mut table = &schema;
        for line in self.to_toml().lines() {
            if let Some(path) = line.strip_prefix("[[").and_then(|l| l.strip_suffix("]]")) {
                comment(&mut out, description(&schema, at(&schema, path)));
                table = &Json::Null;
            } else if let Some(path) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
                let property = at(&schema, path);
                comment(&mut out, description(&schema, property));
                table = resolve(&schema, property);
            } else if let Some((key, _)) = line.split_once(" = ") {
                comment(&mut out, description(&schema, &table["properties"][key]));
            }
            out.push_str(line);
            out.push('\n');
        }
        if self.fleet.is_single() {
            write_single_fleet(&mut out, &schema, &self.fleet);
        }
        out
    }
}

/// `[fleet]` of a single vehicle, which its TOML leaves out: commented out, so that its keys are
/// there to read and to uncomment.
fn write_single_fleet(out: &mut String, root: &Json, fleet: &Fleet) {
    let property = &root["properties"]["fleet"];
    let fields = &resolve(root, property)["properties"];
    out.push('\n');
    comment(out, description(root, property));
    out.push_str("# (one vehicle: the section is absent; uncomment it to fly several)\n# [fleet]\n");
    comment(out, description(root, &fields["vehicles"]));
    let _ = writeln!(out, "# vehicles = {}", fleet.vehicles);
    comment(out, description(root, &fields["vehicle"]));
    out.push_str("# [[fleet.vehicle]]\n# seed = 7\n# vehicle = { mass_kg = 0.6 }\n");
}

/// The property at a dotted table path (`pid`, `trajectory.circle`), `$ref`s followed.
fn at<'a>(root: &'a Json, path: &str) -> &'a Json {
    let mut table = root;
    let mut property = &Json::Null;
    for key in path.split('.') {
        property = &table["properties"][key];
        table = resolve(root, property);
    }
    property
}

/// The schema a property stands for: its `$ref` followed into `$defs`, or itself.
fn resolve<'a>(root: &'a Json, property: &'a Json) -> &'a Json {
    property
        .get("$ref")
        .and_then(Json::as_str)
        .and_then(|r| r.strip_prefix("#/$defs/"))
        .map_or(property, |name| &root["$defs"][name])
}

/// A property's description: its own (the field's doc comment), or its type's.
fn description<'a>(root: &'a Json, property: &'a Json) -> &'a str {
    property
        .get("description")
        .or_else(|| resolve(root, property).get("description"))
        .and_then(Json::as_str)
        .unwrap_or("")
}

/// A doc comment as a reader of a TOML file wants it: rustdoc's links (``[`X`]``,
/// ``[`X`](path)``) as the plain `` `X` ``.
fn plain(doc: &str) -> String {
    let mut out = String::with_capacity(doc.len());
    let mut rest = doc;
    while let Some(open) = rest.find("[`") {
        out.push_str(&rest[..open]);
        let after = &rest[open + 1..];
        let Some(close) = after.find("`]") else {
            out.push_str(&rest[open..]);
            return out;
        };
        out.push_str(&after[..close + 1]);
        rest = &after[close + 2..];
        if rest.starts_with('(')
            && let Some(end) = rest.find(')')
        {
            rest = &rest[end + 1..];
        }
    }
    out.push_str(rest);
    out
}

/// `text` as `# ` lines of at most [`COMMENT_COLUMNS`]; nothing for no text.
fn comment(out: &mut String, text: &str) {
    for paragraph in plain(text).split("\n\n") {
        let mut line = String::from("#");
        for word in paragraph.split_whitespace() {
            if line.len() + 1 + word.len() > COMMENT_COLUMNS && line.len() > 1 {
                out.push_str(&line);
                out.push('\n');
                line = String::from("#");
            }
            line.push(' ');
            line.push_str(word);
        }
        if line.len() > 1 {
            out.push_str(&line);
            out.push('\n');
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Scenario;

    /// Comments aside it is the scenario: it reads back into the same one, for the default and
    /// for a scenario with a fleet and the true-vehicle sections.
    #[test]
    fn the_annotated_scenario_reads_back() {
        let fleet = Scenario::from_toml(
            "[fleet]\nvehicles = 2\n[[fleet.vehicle]]\nseed = 7\nvehicle = { mass_kg = 0.6 }\n\
             [plant]\nmass_kg = 0.6\n",
            "test",
        )
        .expect("a valid fleet scenario");
        for scenario in [Scenario::default(), fleet] {
            let text = scenario.to_annotated_toml();
            let back = Scenario::from_toml(&text, "annotated").unwrap_or_else(|e| panic!("{e}\n{text}"));
            assert_eq!(back, scenario, "{text}");
        }
    }

    /// Every key of the default scenario has a description above it, and the fleet's keys are
    /// shown though a single vehicle's TOML leaves the section out.
    #[test]
    fn every_key_is_described() {
        let text = Scenario::default().to_annotated_toml();
        let lines: Vec<&str> = text.lines().collect();
        for (k, line) in lines.iter().enumerate() {
            if line.contains(" = ") && !line.starts_with('#') {
                assert!(k > 0 && lines[k - 1].starts_with("# "), "{line:?} has no description");
            }
            assert!(line.chars().count() <= super::COMMENT_COLUMNS || !line.starts_with('#'), "{line:?}");
        }
        assert!(text.contains("# [fleet]") && text.contains("# vehicles = 1"), "{text}");
        assert!(text.contains("[vehicle]\n# "), "{text}");
    }

    #[test]
    fn rustdoc_links_read_plain() {
        assert_eq!(super::plain("at most [`MAX`], see [`X::y`](super::X::y)."), "at most `MAX`, see `X::y`.");
        assert_eq!(super::plain("[m s], [0, 2] and [`open"), "[m s], [0, 2] and [`open");
    }
}
