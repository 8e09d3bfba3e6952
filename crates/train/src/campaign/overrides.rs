//! `vla campaign run FILE --set KEY=VALUE`: a campaign file changed for one invocation without
//! editing it (what `scripts/experiments/headline.sh` maps its environment onto). `KEY` is
//! `SECTION.KEY` for a table (`campaign.seeds=[0, 1]`, `report.out=docs/x`) or
//! `SECTION.NAME.KEY` for one entry of a list, found by its name (`evaluation.core.episodes=30`,
//! `condition.lt.from_records=docs/results/ltdata`; a `[[compare]]` by its `name`, else its
//! `exposed` condition; an `[[export]]` by its `condition`). `VALUE` is read as a TOML value,
//! else taken as a string (so `"0"` needs its quotes to stay a string). Applied to the file's
//! TOML before serde reads it, so the result is checked like the file itself.
use toml::{Table, Value};

/// The name an entry of list `section` is found by.
fn entry_name<'a>(section: &str, t: &'a Table) -> Option<&'a str> {
    let key = |k: &str| t.get(k).and_then(Value::as_str);
    match section {
        "compare" => key("name").or_else(|| key("exposed")),
        "export" => key("condition"),
        _ => key("name"),
    }
}

/// Applies one `KEY=VALUE`; the error names the override and what it could not find.
pub fn apply(doc: &mut Table, arg: &str) -> Result<(), String> {
    let err = |m: String| format!("--set {arg}: {m}");
    let (key, v) = arg.split_once('=').ok_or_else(|| err("expected KEY=VALUE".into()))?;
    let parts: Vec<&str> = key.trim().split('.').collect();
    let v = crate::config::override_value(v.trim());
    match parts.as_slice() {
        [section, field] => {
            let sec = doc.entry(section.to_string()).or_insert_with(|| Value::Table(Table::new()));
            let t =
                sec.as_table_mut().ok_or_else(|| err(format!("[{section}] is a list: give {section}.NAME.{field}")))?;
            t.insert(field.to_string(), v);
        }
        [section, name, field] => {
            let list = doc
                .get_mut(*section)
                .and_then(Value::as_array_mut)
                .ok_or_else(|| err(format!("the file has no [[{section}]] list")))?;
            let t = list
                .iter_mut()
                .filter_map(Value::as_table_mut)
                .find(|t| entry_name(section, t) == Some(*name))
                .ok_or_else(|| err(format!("no [[{section}]] is named {name:?}")))?;
            t.insert(field.to_string(), v);
        }
        _ => return Err(err("the key must be SECTION.KEY or SECTION.NAME.KEY".into())),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = r#"
[campaign]
state = "runs/a"
[[condition]]
name = "lt"
config = "lt.toml"
[[evaluation]]
name = "core"
episodes = 50
[[compare]]
exposed = "lt"
reference = "full"
"#;

    #[test]
    fn tables_and_named_entries_take_values() {
        let mut doc: Table = toml::from_str(FILE).unwrap();
        apply(&mut doc, "campaign.state=runs/b").unwrap();
        apply(&mut doc, "campaign.seeds=[0, 1]").unwrap();
        apply(&mut doc, "evaluation.core.episodes=30").unwrap();
        apply(&mut doc, "evaluation.core.seeds=\"0\"").unwrap();
        apply(&mut doc, "condition.lt.from_records=docs/results/ltdata").unwrap();
        apply(&mut doc, "compare.lt.reference=x/eval.json").unwrap();
        assert_eq!(doc["campaign"]["state"].as_str(), Some("runs/b"));
        assert_eq!(doc["campaign"]["seeds"].as_array().unwrap().len(), 2);
        let e = &doc["evaluation"][0];
        assert_eq!((e["episodes"].as_integer(), e["seeds"].as_str()), (Some(30), Some("0")));
        assert_eq!(doc["condition"][0]["from_records"].as_str(), Some("docs/results/ltdata"));
        assert_eq!(doc["compare"][0]["reference"].as_str(), Some("x/eval.json"));
    }

    #[test]
    fn an_override_that_finds_nothing_is_refused() {
        let mut doc: Table = toml::from_str(FILE).unwrap();
        let e = apply(&mut doc, "condition.apa.seeds=[0]").unwrap_err();
        assert!(e.contains("no [[condition]] is named \"apa\""), "{e}");
        let e = apply(&mut doc, "datagen.full.out=x").unwrap_err();
        assert!(e.contains("no [[datagen]] list"), "{e}");
        let e = apply(&mut doc, "condition.seeds=[0]").unwrap_err();
        assert!(e.contains("is a list"), "{e}");
        assert!(apply(&mut doc, "seeds=[0]").unwrap_err().contains("SECTION.KEY"));
        assert!(apply(&mut doc, "campaign.state").unwrap_err().contains("KEY=VALUE"));
    }
}
