//! Editing a head task's BDDL text into a grafted scene (paper §IV Step 2): the head task's
//! primary object leaves `(:objects ...)`, an instance of the tail task's object category joins
//! it, and `:obj_of_interest`, `:init` and `:goal` name the new instance where they named the
//! head object. The tail object takes over the head object's init predicate, so LIBERO's sampler
//! puts it on the same support (table region or object) and it comes to rest at that support's
//! height; x, y are overwritten from the head demo afterwards. LIBERO's parser keeps one list per
//! category (a second `- category` line would replace the first), so an existing category line
//! is extended instead of repeated.
use super::{GraftError, GraftResult};
use std::collections::HashSet;
use std::ops::Range;

/// Byte range of every top-level `(:keyword ...)` group inside `(define ...)`, with its keyword.
fn top_groups(text: &str) -> GraftResult<Vec<(String, Range<usize>)>> {
    let b = text.as_bytes();
    let (mut depth, mut i, mut out, mut start) = (0usize, 0usize, Vec::new(), 0usize);
    while i < b.len() {
        match b[i] {
            b';' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            b'(' => {
                depth += 1;
                if depth == 2 {
                    start = i;
                }
            }
            b')' => {
                if depth == 0 {
                    return Err(GraftError::Bddl(format!("unbalanced ')' at byte {i}")));
                }
                if depth == 2 {
                    out.push((first_word(&text[start + 1..i]).to_ascii_lowercase(), start..i + 1));
                }
                depth -= 1;
            }
            _ => {}
        }
        i += 1;
    }
    if depth != 0 {
        return Err(GraftError::Bddl("unbalanced '(' (the text ends inside a group)".into()));
    }
    Ok(out)
}

fn first_word(s: &str) -> &str {
    s.split(|c: char| c.is_whitespace() || c == '(' || c == ')').find(|w| !w.is_empty()).unwrap_or("")
}

/// The range of a top-level group and its body (the text after the keyword).
fn section<'t>(text: &'t str, groups: &[(String, Range<usize>)], kw: &str) -> GraftResult<(Range<usize>, &'t str)> {
    let (_, r) =
        groups.iter().find(|(k, _)| k == kw).ok_or_else(|| GraftError::Bddl(format!("no ({kw} ...) section")))?;
    Ok((r.clone(), &text[r.start + 1 + kw.len()..r.end - 1]))
}

/// Parenthesised children of a group body, as (first word, byte range within `body`).
fn children(body: &str) -> Vec<(String, Range<usize>)> {
    let (mut depth, mut start, mut out) = (0usize, 0usize, Vec::new());
    for (i, c) in body.bytes().enumerate() {
        if c == b'(' {
            if depth == 0 {
                start = i;
            }
            depth += 1;
        } else if c == b')' && depth > 0 {
            depth -= 1;
            if depth == 0 {
                out.push((first_word(&body[start + 1..i]).to_string(), start..i + 1));
            }
        }
    }
    out
}

/// `a b - cat  c - cat2` → [(["a","b"],"cat"), (["c"],"cat2")].
fn parse_typed_list(body: &str, what: &str) -> GraftResult<Vec<(Vec<String>, String)>> {
    let (mut out, mut names) = (Vec::new(), Vec::new());
    let mut toks = body.split_whitespace();
    while let Some(t) = toks.next() {
        if t == "-" {
            let cat =
                toks.next().ok_or_else(|| GraftError::Bddl(format!("({what} ...) ends with '-' and no category")))?;
            out.push((std::mem::take(&mut names), cat.to_string()));
        } else {
            names.push(t.to_string());
        }
    }
    if !names.is_empty() {
        return Err(GraftError::Bddl(format!("({what} ...): {} has no '- category'", names.join(" "))));
    }
    Ok(out)
}

fn is_word(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

/// Replaces whole words (letters, digits and `_`) equal to `old`.
pub fn rename_word(text: &str, old: &str, new: &str) -> String {
    if old.is_empty() {
        return text.to_string();
    }
    let (b, mut out, mut i) = (text.as_bytes(), String::with_capacity(text.len()), 0usize);
    while let Some(off) = text[i..].find(old) {
        let (s, e) = (i + off, i + off + old.len());
        let whole = (s == 0 || !is_word(b[s - 1])) && (e == b.len() || !is_word(b[e]));
        out.push_str(&text[i..s]);
        out.push_str(if whole { new } else { old });
        i = e;
    }
    out.push_str(&text[i..]);
    out
}

fn words(s: &str) -> impl Iterator<Item = &str> {
    s.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).filter(|w| !w.is_empty())
}

/// A BDDL number: a float literal, `pi`, `pi/k` or `k*pi`, optionally negative (LIBERO
/// evaluates these with Python's `eval`).
fn bddl_number(s: &str) -> GraftResult<f64> {
    let pi = std::f64::consts::PI;
    let bad = || GraftError::Bddl(format!("cannot read the number '{s}'"));
    let (neg, t) = s.strip_prefix('-').map_or((false, s), |r| (true, r));
    let v = if let Ok(v) = t.parse::<f64>() {
        v
    } else if t == "pi" || t == "np.pi" {
        pi
    } else if let Some(k) = t.strip_prefix("pi/").or_else(|| t.strip_prefix("np.pi/")) {
        pi / k.parse::<f64>().map_err(|_| bad())?
    } else if let Some(k) = t.strip_suffix("*pi").or_else(|| t.strip_suffix("*np.pi")) {
        pi * k.parse::<f64>().map_err(|_| bad())?
    } else {
        return Err(bad());
    };
    Ok(if neg { -v } else { v })
}

/// The region an object starts in by `(On object <target>_<region>)`: (full key, target, the
/// region entry's range in `text`). `None` when it starts on another object.
fn init_region_of(
    text: &str,
    groups: &[(String, Range<usize>)],
    object: &str,
) -> GraftResult<Option<(String, String, Range<usize>)>> {
    let (_, init) = section(text, groups, ":init")?;
    let place = children(init).into_iter().find_map(|(_, r)| {
        let w: Vec<&str> = init[r.start + 1..r.end - 1].split_whitespace().collect();
        (w.len() == 3 && w[0].eq_ignore_ascii_case("on") && w[1] == object).then(|| w[2].to_string())
    });
    let Some(place) = place else { return Ok(None) };
    let Ok((rr, regions)) = section(text, groups, ":regions") else { return Ok(None) };
    let offset = rr.start + 1 + ":regions".len();
    for (name, r) in children(regions) {
        let entry = &regions[r.start + 1..r.end - 1];
        for (kw, sr) in children(entry) {
            if kw == ":target" {
                let target = entry[sr.start + 1..sr.end - 1].split_whitespace().nth(1).unwrap_or("");
                if format!("{target}_{name}") == place {
                    return Ok(Some((place, target.to_string(), offset + r.start..offset + r.end)));
                }
            }
        }
    }
    Ok(None)
}

/// The `:yaw_rotation` range of the region a task's object starts in; `None` when it starts on
/// another object or its region keeps LIBERO's default `(0 0)`.
pub fn init_region_yaw(bddl: &str, object: &str) -> GraftResult<Option<[f64; 2]>> {
    let groups = top_groups(bddl)?;
    let Some((_, _, r)) = init_region_of(bddl, &groups, object)? else { return Ok(None) };
    let entry = &bddl[r.start + 1..r.end - 1];
    let Some((_, yr)) = children(entry).into_iter().find(|(k, _)| k == ":yaw_rotation") else { return Ok(None) };
    let nums: Vec<&str> = entry[yr.start + 1..yr.end - 1]
        .split(|c: char| c.is_whitespace() || c == '(' || c == ')')
        .filter(|w| !w.is_empty())
        .skip(1)
        .collect();
    if nums.len() != 2 {
        return Err(GraftError::Bddl(format!(
            "the init region of {object}: :yaw_rotation needs two numbers, found {}",
            nums.len()
        )));
    }
    let yaw = [bddl_number(nums[0])?, bddl_number(nums[1])?];
    Ok((yaw != [0.0, 0.0]).then_some(yaw))
}

/// An edited BDDL text and the instance name the tail object got in it.
#[derive(Debug, Clone, PartialEq)]
pub struct BddlGraft {
    pub text: String,
    /// `<category>_<n>` with the smallest n no other object or fixture uses.
    pub tail_instance: String,
    /// Whether the tail task's yaw range was applied (needs the head object to start in a region).
    pub yaw_applied: bool,
}

/// Name of the region added to carry the tail task's yaw range.
pub const GRAFT_REGION: &str = "apa_graft_region";

/// Builds the grafted scene's BDDL (module docs). `tail_yaw` (from [`init_region_yaw`] of the
/// tail task) gives the tail object its task's orientation range through a copy of the head
/// object's init region; `language` replaces the `:language` line.
pub fn graft_bddl(
    head_bddl: &str,
    head_object: &str,
    tail_category: &str,
    tail_yaw: Option<[f64; 2]>,
    language: &str,
) -> GraftResult<BddlGraft> {
    let bad = |m: String| GraftError::Bddl(m);
    if tail_category.is_empty() || !tail_category.bytes().all(is_word) {
        return Err(bad(format!("'{tail_category}' is not a LIBERO object category")));
    }
    let groups = top_groups(head_bddl)?;
    let (obj_range, obj_body) = section(head_bddl, &groups, ":objects")?;
    let mut typed = parse_typed_list(obj_body, ":objects")?;
    let before: usize = typed.iter().map(|(n, _)| n.len()).sum();
    typed.iter_mut().for_each(|(names, _)| names.retain(|n| n != head_object));
    if typed.iter().map(|(n, _)| n.len()).sum::<usize>() == before {
        return Err(bad(format!("the head object '{head_object}' is not in (:objects ...)")));
    }
    typed.retain(|(n, _)| !n.is_empty());
    let mut used: HashSet<String> = typed.iter().flat_map(|(n, _)| n.iter().cloned()).collect();
    if let Ok((_, fx)) = section(head_bddl, &groups, ":fixtures") {
        used.extend(parse_typed_list(fx, ":fixtures")?.into_iter().flat_map(|(n, _)| n));
    }
    let tail_instance = (1..).map(|k| format!("{tail_category}_{k}")).find(|n| !used.contains(n)).unwrap_or_default();
    match typed.iter_mut().find(|(_, c)| c == tail_category) {
        Some((names, _)) => names.push(tail_instance.clone()),
        None => typed.push((vec![tail_instance.clone()], tail_category.to_string())),
    }
    let listed: String = typed.iter().map(|(n, c)| format!("    {} - {c}\n", n.join(" "))).collect();
    let mut edits: Vec<(Range<usize>, String)> = vec![(obj_range, format!("(:objects\n{listed}  )"))];

    // The tail task's yaw range: a copy of the head object's init region that carries it.
    let mut new_place = None;
    if let Some(yaw) = tail_yaw {
        if let Some((place, target, r)) = init_region_of(head_bddl, &groups, head_object)? {
            let entry = &head_bddl[r.start + 1..r.end - 1];
            let kept: Vec<&str> =
                children(entry).into_iter().filter(|(k, _)| k != ":yaw_rotation").map(|(_, sr)| &entry[sr]).collect();
            let region = format!(
                "  ({GRAFT_REGION}\n          {}\n          (:yaw_rotation (\n              ({:?} {:?})\n            )\n          )\n      )\n    ",
                kept.join("\n          "),
                yaw[0],
                yaw[1]
            );
            let (rr, _) = section(head_bddl, &groups, ":regions")?;
            edits.push((rr.end - 1..rr.end - 1, region));
            new_place = Some((place, format!("{target}_{GRAFT_REGION}")));
        }
    }
    for kw in [":obj_of_interest", ":init", ":goal"] {
        let (r, _) = section(head_bddl, &groups, kw)?;
        let mut t = rename_word(&head_bddl[r.clone()], head_object, &tail_instance);
        if let (":init", Some((old, new))) = (kw, &new_place) {
            t = t.replace(&format!("{tail_instance} {old})"), &format!("{tail_instance} {new})"));
        }
        edits.push((r, t));
    }
    if let Ok((r, _)) = section(head_bddl, &groups, ":language") {
        edits.push((r, format!("(:language {language})")));
    }
    // Apply back to front so the earlier ranges stay valid.
    edits.sort_by_key(|(r, _)| std::cmp::Reverse(r.start));
    let mut text = head_bddl.to_string();
    for (r, t) in edits {
        text.replace_range(r, &t);
    }
    // Nothing may still refer to the removed object or to a part of it (a region on it).
    if head_object != tail_instance {
        let check = top_groups(&text)?;
        let prefix = format!("{head_object}_");
        for kw in [":obj_of_interest", ":init", ":goal"] {
            let (_, body) = section(&text, &check, kw)?;
            if let Some(w) = words(body).find(|w| *w == head_object || w.starts_with(&prefix)) {
                return Err(bad(format!("({kw} ...) still refers to '{w}' of the removed object")));
            }
        }
    }
    Ok(BddlGraft { text, tail_instance, yaw_applied: new_place.is_some() })
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "(define (problem LIBERO_Tabletop_Manipulation)
  (:domain robosuite)
  (:language Pick the akita black bowl next to the plate and place it on the plate)
    (:regions
      (plate_region
          (:target main_table)
          (:ranges (
              (0.05 0.19 0.07 0.21)
            )
          )
      )
      (next_to_plate_region
          (:target main_table)
          (:ranges (
              (0.0 0.3 0.02 0.32)
            )
          )
      )
      (cabinet_region
          (:target main_table)
          (:ranges (
              (0.02 -0.28 0.04 -0.26)
            )
          )
          (:yaw_rotation (
              (pi/2 3.141592653589793)
            )
          )
      )
    )

  (:fixtures
    main_table - table
    wooden_cabinet_1 - wooden_cabinet
  )

  (:objects
    akita_black_bowl_1 akita_black_bowl_2 - akita_black_bowl
    plate_1 - plate
  )

  (:obj_of_interest
    akita_black_bowl_1
    plate_1
  )

  (:init
    (On akita_black_bowl_1 main_table_next_to_plate_region) ; the bowl
    (On akita_black_bowl_2 akita_black_bowl_1)
    (On plate_1 main_table_plate_region)
    (On wooden_cabinet_1 main_table_cabinet_region)
  )

  (:goal
    (And (On akita_black_bowl_1 plate_1))
  )
)
";

    #[test]
    fn swaps_the_object_everywhere_it_is_named() {
        let g = graft_bddl(HEAD, "akita_black_bowl_1", "ketchup", None, "approach the ketchup").unwrap();
        assert_eq!(g.tail_instance, "ketchup_1");
        assert!(!g.yaw_applied);
        let t = &g.text;
        assert!(t.contains("    akita_black_bowl_2 - akita_black_bowl\n"), "{t}");
        assert!(t.contains("    ketchup_1 - ketchup\n"), "{t}");
        assert!(t.contains("(On ketchup_1 main_table_next_to_plate_region)"), "{t}");
        assert!(t.contains("(On akita_black_bowl_2 ketchup_1)"), "{t}");
        assert!(t.contains("(And (On ketchup_1 plate_1))"), "{t}");
        assert!(t.contains("(:language approach the ketchup)"), "{t}");
        assert!(t.contains("(:obj_of_interest\n    ketchup_1\n    plate_1\n  )"), "{t}");
        assert!(!words(t).any(|w| w == "akita_black_bowl_1"), "{t}");
        // The regions are untouched, the text still parses into the same sections.
        let g2 = top_groups(t).unwrap();
        let kws: Vec<&str> = g2.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(
            kws,
            [
                "problem",
                ":domain",
                ":language",
                ":regions",
                ":fixtures",
                ":objects",
                ":obj_of_interest",
                ":init",
                ":goal"
            ]
        );
    }

    #[test]
    fn instance_names_stay_unique_and_categories_are_not_repeated() {
        // Another plate: the scene already has plate_1.
        let g = graft_bddl(HEAD, "akita_black_bowl_1", "plate", None, "approach the plate").unwrap();
        assert_eq!(g.tail_instance, "plate_2");
        assert!(g.text.contains("    plate_1 plate_2 - plate\n"), "{}", g.text);
        assert_eq!(g.text.matches("- plate\n").count(), 1);
        // The same category as the head object: the freed name is reused.
        let g = graft_bddl(HEAD, "akita_black_bowl_1", "akita_black_bowl", None, "approach the bowl").unwrap();
        assert_eq!(g.tail_instance, "akita_black_bowl_1");
        assert!(g.text.contains("    akita_black_bowl_2 akita_black_bowl_1 - akita_black_bowl\n"), "{}", g.text);
        // A fixture name is not reused.
        let g = graft_bddl(HEAD, "plate_1", "wooden_cabinet", None, "x").unwrap();
        assert_eq!(g.tail_instance, "wooden_cabinet_2");
    }

    #[test]
    fn the_tail_yaw_range_travels_in_a_copied_region() {
        let g = graft_bddl(HEAD, "akita_black_bowl_1", "wine_bottle", Some([0.5, 1.0]), "approach the wine bottle")
            .unwrap();
        assert!(g.yaw_applied);
        assert!(g.text.contains("(On wine_bottle_1 main_table_apa_graft_region)"), "{}", g.text);
        assert_eq!(init_region_yaw(&g.text, "wine_bottle_1").unwrap(), Some([0.5, 1.0]));
        assert_eq!(init_region_yaw(&g.text, "plate_1").unwrap(), None);
        // The copy keeps the head region's ranges.
        let groups = top_groups(&g.text).unwrap();
        let (_, _, r) = init_region_of(&g.text, &groups, "wine_bottle_1").unwrap().unwrap();
        assert!(g.text[r].contains("(0.0 0.3 0.02 0.32)"));
        // Yaw of a region given with pi.
        let y = init_region_yaw(HEAD, "wooden_cabinet_1").unwrap().unwrap();
        assert!((y[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12 && (y[1] - std::f64::consts::PI).abs() < 1e-12);
        // An object that starts on another object has no region to carry a yaw.
        let g = graft_bddl(HEAD, "akita_black_bowl_2", "ketchup", Some([0.5, 1.0]), "x").unwrap();
        assert!(!g.yaw_applied);
    }

    #[test]
    fn bad_input_is_refused_with_its_name() {
        let e = graft_bddl(HEAD, "milk_1", "ketchup", None, "x").unwrap_err().to_string();
        assert!(e.contains("milk_1"), "{e}");
        let e = graft_bddl(HEAD, "akita_black_bowl_1", "Ketchup Bottle", None, "x").unwrap_err().to_string();
        assert!(e.contains("Ketchup Bottle"), "{e}");
        let e = graft_bddl("(define (problem x) (:objects a - b)", "a", "c", None, "x").unwrap_err().to_string();
        assert!(e.contains("unbalanced"), "{e}");
        let e = graft_bddl("(define (problem x) (:objects a - b))", "a", "c", None, "x").unwrap_err().to_string();
        assert!(e.contains(":obj_of_interest"), "{e}");
        // A region of the removed object referred to by another object's init.
        let t = HEAD.replace("(On plate_1 main_table_plate_region)", "(On plate_1 akita_black_bowl_1_top_region)");
        let e = graft_bddl(&t, "akita_black_bowl_1", "ketchup", None, "x").unwrap_err().to_string();
        assert!(e.contains("akita_black_bowl_1_top_region"), "{e}");
    }

    #[test]
    fn word_renames_respect_boundaries() {
        assert_eq!(rename_word("a_1 a_10 xa_1 a_1)", "a_1", "b"), "b a_10 xa_1 b)");
        assert_eq!(bddl_number("-pi").unwrap(), -std::f64::consts::PI);
        assert_eq!(bddl_number("2*pi").unwrap(), 2.0 * std::f64::consts::PI);
        assert!(bddl_number("tau").is_err());
    }
}
