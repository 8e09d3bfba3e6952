//! The pure dataset pipeline end to end, as the trainer will run it: parse the CLI task set
//! and count preset, choose the LT subset from the FULL availability, save / reload the
//! spec, format instructions (APA Step 3), build demo entries with augmented tail demos,
//! compute normalization statistics, and stream.

use data::construct::{select_demos, AvailableDemos, DatasetSpec};
use data::instruction::{format_augmented, parse_instruction};
use data::stats::{NormStatsBuilder, ACTION_DIM};
use data::stream::{demos_per_task, DemoEntry, SampleStream, Sampling};
use data::task_set::{parse_counts, parse_task_set};
use data::tasks::core_entry;

#[test]
fn lt_dataset_with_apa_from_cli_strings() {
    let tasks = parse_task_set("core").unwrap();
    let counts = parse_counts("lt", &tasks).unwrap();
    let available: Vec<AvailableDemos> = tasks
        .iter()
        .map(|t| AvailableDemos {
            task: t.id(),
            demos: (0..core_entry(t).unwrap().full).map(|i| format!("demo_{i}")).collect(),
        })
        .collect();
    let spec = select_demos(&available, &counts, 2026).unwrap();
    assert_eq!(spec.demo_counts(), [46, 28, 19, 15, 11, 9, 8, 7, 6, 5]);
    assert_eq!(spec.total_demos(), 154);
    assert_eq!(spec.head_tail().head, [0, 1, 2]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dataset_spec.json");
    spec.save(&path).unwrap();
    let spec = DatasetSpec::load(&path).unwrap();

    // Instruction table: formatted originals, then "approach the X" for tail tasks.
    let parsed: Vec<_> = tasks.iter().map(|t| parse_instruction(t.instruction).unwrap()).collect();
    let mut instructions: Vec<String> = parsed.iter().map(|p| p.formatted()).collect();
    let tail = spec.head_tail().tail;
    let augmented_id = |k: usize| tasks.len() + k;
    for &j in &tail {
        instructions.push(format_augmented(&parsed[j].target_object));
    }
    assert_eq!(instructions[augmented_id(0)], "approach the ketchup");
    assert_eq!(instructions[augmented_id(6)], "approach the wine bottle");

    let mut stats = NormStatsBuilder::new(ACTION_DIM);
    let mut originals = Vec::new();
    for (task, sel) in spec.tasks.iter().enumerate() {
        for id in &sel.demos {
            let demo: usize = id.trim_start_matches("demo_").parse().unwrap();
            let len = 60 + (demo * 7 + task) % 50;
            let actions: Vec<f32> =
                (0..len * ACTION_DIM).map(|i| ((i * 31 + demo) % 200) as f32 / 100.0 - 1.0).collect();
            stats.push_flat(&format!("{}:{id}", sel.task), &actions).unwrap();
            originals.push(DemoEntry { task, instruction: task, len, file: task, demo, augmented: false });
        }
    }
    let stats = stats.finish().unwrap();
    assert_eq!(stats.demos, 154);
    assert!(stats.q01.iter().zip(&stats.q99).all(|(lo, hi)| -1.0 <= *lo && lo < hi && *hi <= 1.0));

    let augmented: Vec<DemoEntry> = tail
        .iter()
        .enumerate()
        .flat_map(|(k, &task)| {
            (0..6).map(move |d| DemoEntry {
                task,
                instruction: augmented_id(k),
                len: 45,
                file: 100 + k,
                demo: d,
                augmented: true,
            })
        })
        .collect();
    let mut stream = SampleStream::apa(originals, augmented, 1).unwrap();
    assert_eq!(demos_per_task(stream.entries()), [46, 28, 19, 21, 17, 15, 14, 13, 12, 11]);
    let epoch = stream.next_batch(stream.epoch_len());
    assert!(epoch.iter().all(|s| s.epoch == 0));
    let approach = epoch
        .iter()
        .filter(|s| {
            instructions[stream.entries()[s.entry].instruction].starts_with("approach the ")
                && !instructions[stream.entries()[s.entry].instruction].contains(" then ")
        })
        .count();
    assert_eq!(approach, 7 * 6 * 45);

    // The baseline re-sampling over the same originals needs no augmented entries.
    let originals: Vec<DemoEntry> = stream.entries().iter().filter(|e| !e.augmented).copied().collect();
    let resampled = SampleStream::new(originals, Sampling::Resampled { q: 0.25 }, 1).unwrap();
    let p = resampled.task_probabilities().unwrap();
    assert!(p.windows(2).all(|w| w[0] >= w[1]), "tail tasks must not get more weight than head ones: {p:?}");
}
