//! APA Step 3, instruction formatting (paper §IV): original demos get
//! "approach the \[target_object\] then \[verb_phrase_1\] and \[verb_phrase_2\]", augmented
//! (approach-only) demos get "approach the \[target_object\]".
//!
//! The parser covers the LIBERO grammar of the Core and pretraining tasks:
//! - `pick [up] the X [modifier] and place|put it <prep> Y` → target X (the words before
//!   the first preposition), vp1 = everything before " and ", vp2 = `place it <prep> Y`;
//! - `put the X <prep> Y` → target X, vp1 = `pick up the X`, vp2 = `place it <prep> Y`
//!   (chosen over "put the X" so every two-phase instruction reads grasp-then-place, the
//!   same phrasing as the pick-and-place tasks);
//! - `push the X <prep> Y` → target X, vp1 = `push the X`, vp2 = `move it <prep> Y`.
//!
//! Input is lower-cased, whitespace-collapsed and stripped of a final period. Anything
//! else (open / turn on, two objects, two clauses) is an error naming the instruction.
//! The augmented template takes the target exactly as parsed from the tail task's own
//! instruction, so a task's original and augmented instructions share the same words.

use crate::error::{DataError, Result};

/// An instruction split into the parts the APA templates need.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParsedInstruction {
    pub target_object: String,
    pub verb_phrase_1: String,
    pub verb_phrase_2: String,
}

impl ParsedInstruction {
    /// "approach the \[target\] then \[vp1\] and \[vp2\]".
    pub fn formatted(&self) -> String {
        format!("approach the {} then {} and {}", self.target_object, self.verb_phrase_1, self.verb_phrase_2)
    }
}

/// Words that end an object's noun phrase and start a location.
const PREPOSITIONS: &[&str] = &[
    "next", "on", "in", "into", "onto", "inside", "between", "from", "at", "near", "under", "beside", "behind", "to",
    "of", "above", "below", "over", "towards", "toward", "by", "along", "across", "around", "against",
];

fn normalize(instr: &str) -> String {
    let lower = instr.trim().trim_end_matches('.').to_lowercase();
    lower.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Split "the X <prep> rest" into (X, "<prep> rest"); rest may be empty.
fn split_object<'a>(phrase: &'a str, fail: &dyn Fn(String) -> DataError) -> Result<(String, String)> {
    let words: Vec<&'a str> = phrase.split(' ').collect();
    if words.first() != Some(&"the") {
        return Err(fail(format!("expected 'the <object>' but found '{phrase}'")));
    }
    let end = words.iter().skip(1).position(|w| PREPOSITIONS.contains(w)).map_or(words.len(), |p| p + 1);
    let object = words[1..end].join(" ");
    if object.is_empty() {
        return Err(fail("no object name after 'the'".into()));
    }
    if object.split(' ').any(|w| w == "and" || w == "both") {
        return Err(fail(format!("'{object}' names more than one object")));
    }
    Ok((object, words[end..].join(" ")))
}

/// A location "<prep> Y" with no second clause (" and <verb> ...").
fn check_location(location: &str, fail: &dyn Fn(String) -> DataError) -> Result<()> {
    let words: Vec<&str> = location.split(' ').collect();
    if location.is_empty() || !PREPOSITIONS.contains(&words[0]) || words.len() < 2 {
        return Err(fail(format!("expected a destination like 'on the plate' but found '{location}'")));
    }
    for pair in words.windows(2) {
        if pair[0] == "and" && pair[1] != "the" {
            return Err(fail(format!("'{location}' holds a second step ('and {} ...')", pair[1])));
        }
    }
    Ok(())
}

/// Parse an instruction of the grammar in the module docs.
pub fn parse_instruction(instr: &str) -> Result<ParsedInstruction> {
    let text = normalize(instr);
    let fail = |reason: String| DataError::Instruction { instruction: instr.to_string(), reason };
    let parsed = |t: String, v1: String, v2: String| ParsedInstruction {
        target_object: t,
        verb_phrase_1: v1,
        verb_phrase_2: v2,
    };

    if let Some(rest) = text.strip_prefix("pick up ").or_else(|| text.strip_prefix("pick ")) {
        let split = [" and place it ", " and put it "].iter().find_map(|sep| rest.find(sep).map(|i| (i, *sep)));
        let Some((at, sep)) = split else {
            return Err(fail("a pick instruction needs '... and place it <destination>'".into()));
        };
        let (object, _modifier) = split_object(&rest[..at], &fail)?;
        let location = &rest[at + sep.len()..];
        check_location(location, &fail)?;
        let vp1 = text[..text.len() - rest.len() + at].to_string();
        let vp2 = format!("{} {location}", sep.trim_start_matches(" and ").trim_end());
        return Ok(parsed(object, vp1, vp2));
    }
    for (verb, vp1_verb, vp2_verb) in [("put ", "pick up", "place it"), ("push ", "push", "move it")] {
        if let Some(rest) = text.strip_prefix(verb) {
            let (object, location) = split_object(rest, &fail)?;
            check_location(&location, &fail)?;
            return Ok(parsed(object.clone(), format!("{vp1_verb} the {object}"), format!("{vp2_verb} {location}")));
        }
    }
    let verb = text.split(' ').next().unwrap_or_default();
    Err(fail(format!(
        "unsupported verb '{verb}': expected 'pick up the X and place it <prep> Y', 'put the X <prep> Y' or 'push the X <prep> Y'"
    )))
}

/// The original-demo instruction: "approach the \[target\] then \[vp1\] and \[vp2\]".
pub fn format_original(instr: &str) -> Result<String> {
    Ok(parse_instruction(instr)?.formatted())
}

/// The augmented-demo instruction: "approach the \[target\]".
pub fn format_augmented(target_object: &str) -> String {
    format!("approach the {}", target_object.trim())
}

/// Category names whose words differ from the underscores-to-spaces default.
const NATURAL_NAMES: &[(&str, &str)] = &[
    ("akita_black_bowl", "black bowl"),
    ("cookies", "cookie box"),
    ("glazed_rim_porcelain_ramekin", "ramekin"),
    ("flat_stove", "stove"),
    ("chefmate_8_frypan", "frying pan"),
    ("simple_rack", "rack"),
    ("new_salad_dressing", "salad dressing"),
    ("porcelain_mug", "white mug"),
    ("red_coffee_mug", "red mug"),
    ("white_yellow_mug", "yellow and white mug"),
];

/// LIBERO object category of an instance name: `akita_black_bowl_1` → `akita_black_bowl`
/// (a category name is returned unchanged).
pub fn object_category(name: &str) -> &str {
    match name.rsplit_once('_') {
        Some((stem, n)) if !stem.is_empty() && !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) => stem,
        _ => name,
    }
}

/// Natural-language name of a LIBERO object instance or category:
/// `akita_black_bowl_1` → "black bowl", `alphabet_soup_1` → "alphabet soup".
/// Region / site names (`wooden_cabinet_1_top_side`) are refused: they are not objects.
pub fn natural_object_name(name: &str) -> Result<String> {
    let fail = |reason: &str| DataError::ObjectName { name: name.to_string(), reason: reason.into() };
    if name.is_empty() || !name.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_') {
        return Err(fail("expected lower-case letters, digits and underscores"));
    }
    let category = object_category(name);
    let parts: Vec<&str> = category.split('_').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(fail("empty word between underscores"));
    }
    if parts.iter().skip(1).any(|p| p.bytes().all(|b| b.is_ascii_digit()))
        && !NATURAL_NAMES.iter().any(|(c, _)| *c == category)
    {
        return Err(fail("looks like a region or site name (<object>_<n>_<part>), not an object"));
    }
    Ok(NATURAL_NAMES
        .iter()
        .find(|(c, _)| *c == category)
        .map_or_else(|| parts.join(" "), |(_, words)| words.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_ten_core_instructions() {
        let expected = [
            ("black bowl", "pick up the black bowl next to the plate", "place it on the plate"),
            ("black bowl", "pick up the black bowl next to the cookie box", "place it on the plate"),
            ("black bowl", "pick up the black bowl on the cookie box", "place it on the plate"),
            ("ketchup", "pick up the ketchup", "place it in the basket"),
            ("alphabet soup", "pick up the alphabet soup", "place it in the basket"),
            ("plate", "push the plate", "move it to the front of the stove"),
            ("bowl", "pick up the bowl", "place it on top of the cabinet"),
            ("cream cheese", "pick up the cream cheese", "place it in the bowl"),
            ("wine bottle", "pick up the wine bottle", "place it on top of the cabinet"),
            ("wine bottle", "pick up the wine bottle", "place it on the rack"),
        ];
        let formatted = [
            "approach the black bowl then pick up the black bowl next to the plate and place it on the plate",
            "approach the black bowl then pick up the black bowl next to the cookie box and place it on the plate",
            "approach the black bowl then pick up the black bowl on the cookie box and place it on the plate",
            "approach the ketchup then pick up the ketchup and place it in the basket",
            "approach the alphabet soup then pick up the alphabet soup and place it in the basket",
            "approach the plate then push the plate and move it to the front of the stove",
            "approach the bowl then pick up the bowl and place it on top of the cabinet",
            "approach the cream cheese then pick up the cream cheese and place it in the bowl",
            "approach the wine bottle then pick up the wine bottle and place it on top of the cabinet",
            "approach the wine bottle then pick up the wine bottle and place it on the rack",
        ];
        for (i, core) in crate::tasks::CORE_TASKS.iter().enumerate() {
            let p = parse_instruction(core.task.instruction).unwrap();
            let (t, v1, v2) = expected[i];
            assert_eq!((p.target_object.as_str(), p.verb_phrase_1.as_str(), p.verb_phrase_2.as_str()), (t, v1, v2));
            assert_eq!(format_original(core.task.instruction).unwrap(), formatted[i]);
            // The parsed target names the task's primary object (same head noun).
            let natural = natural_object_name(core.task.primary_object).unwrap();
            assert_eq!(natural.rsplit(' ').next(), t.rsplit(' ').next(), "task {}", core.index);
        }
        assert_eq!(format_augmented("cream cheese"), "approach the cream cheese");
        // Case, spacing and a final period do not matter.
        assert_eq!(
            format_original("  Put the Wine bottle   on the rack. ").unwrap(),
            "approach the wine bottle then pick up the wine bottle and place it on the rack"
        );
    }

    #[test]
    fn general_libero_instructions() {
        for task in crate::tasks::PRETRAIN_TASKS.iter() {
            let p = parse_instruction(task.instruction).unwrap();
            assert_eq!(p.target_object, natural_object_name(task.primary_object).unwrap(), "{}", task.name);
        }
        let p = parse_instruction("pick up the black bowl between the plate and the ramekin and place it on the plate")
            .unwrap();
        assert_eq!(p.verb_phrase_1, "pick up the black bowl between the plate and the ramekin");
        let p = parse_instruction("pick up the alphabet soup and put it in the basket").unwrap();
        assert_eq!(p.verb_phrase_2, "put it in the basket");
        let p = parse_instruction("Pick the akita black bowl on the cookies box and place it on the plate").unwrap();
        assert_eq!(p.target_object, "akita black bowl");
        assert_eq!(p.verb_phrase_1, "pick the akita black bowl on the cookies box");
        let p = parse_instruction("put the bowl between the plate and the ramekin").unwrap();
        assert_eq!(p.verb_phrase_2, "place it between the plate and the ramekin");
    }

    #[test]
    fn object_names() {
        for (name, words) in [
            ("akita_black_bowl_1", "black bowl"),
            ("alphabet_soup_1", "alphabet soup"),
            ("cream_cheese_1", "cream cheese"),
            ("wine_bottle_1", "wine bottle"),
            ("ketchup_1", "ketchup"),
            ("plate_1", "plate"),
            ("basket_1", "basket"),
            ("cookies_1", "cookie box"),
            ("glazed_rim_porcelain_ramekin_1", "ramekin"),
            ("chefmate_8_frypan_1", "frying pan"),
            ("wine_rack_1", "wine rack"),
            ("wooden_cabinet", "wooden cabinet"),
            ("bbq_sauce_12", "bbq sauce"),
        ] {
            assert_eq!(natural_object_name(name).unwrap(), words, "{name}");
        }
        assert_eq!(object_category("ketchup_1"), "ketchup");
        assert_eq!(object_category("ketchup"), "ketchup");
        for bad in ["", "Ketchup_1", "wine__bottle", "wooden_cabinet_1_top_side", "main table"] {
            assert!(natural_object_name(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn unsupported_instructions_are_errors() {
        for (instr, needle) in [
            ("open the middle drawer of the cabinet", "unsupported verb 'open'"),
            ("turn on the stove", "unsupported verb 'turn'"),
            ("put both the alphabet soup and the tomato sauce in the basket", "expected 'the <object>'"),
            ("put the black bowl in the bottom drawer of the cabinet and close it", "second step"),
            ("put the white mug on the left plate and put the yellow and white mug on the right plate", "second step"),
            ("pick up the ketchup", "and place it"),
            ("put the bowl", "destination"),
            ("pick up the and place it on the plate", "no object name"),
        ] {
            let msg = parse_instruction(instr).unwrap_err().to_string();
            assert!(msg.contains(needle) && msg.contains(instr), "{instr}: {msg}");
        }
    }
}
