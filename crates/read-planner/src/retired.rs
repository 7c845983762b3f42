//! Options the project measured, found not to help, and removed: one table, read by model
//! and checkpoint loading (a file that records one at the paper's value still loads, one
//! that used it is refused with its name), by `read-cli` (the old flags fail naming what
//! happened) and by `read_rs.train` (the old keywords likewise).
//!
//! Each option's results stay in docs/results; the code is at [`LAST_COMMIT`].

use serde_json::Value;

/// The last commit whose code has every retired option.
pub const LAST_COMMIT: &str = "c78c973";

/// What a retired option was set to when it was off (the paper's setting).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PaperValue {
    /// A flag that was off.
    False,
    /// A number at this value.
    Number(f64),
    /// An optional setting that was absent (`null`).
    Null,
    /// A name (an enum's variant).
    Name(&'static str),
}

impl PaperValue {
    fn matches(self, value: &Value) -> bool {
        match self {
            PaperValue::False => value == &Value::Bool(false),
            PaperValue::Number(x) => value.as_f64() == Some(x),
            PaperValue::Null => value.is_null(),
            PaperValue::Name(name) => value.as_str() == Some(name),
        }
    }
}

/// One retired option.
#[derive(Debug, Clone, Copy)]
pub struct RetiredOption {
    /// Where a model's `config.json` recorded it: the object (dotted) and the key.
    pub section: &'static str,
    /// The key in that object (also `read_rs.train`'s keyword, for training options).
    pub key: &'static str,
    /// `read-cli`'s flag (without `--`), when it had one.
    pub flag: Option<&'static str>,
    /// Its value when off.
    pub paper: PaperValue,
    /// What was measured, in a few words, and where.
    pub why: &'static str,
}

impl RetiredOption {
    /// The message a user of the option gets.
    pub fn message(&self, spelt: &str) -> String {
        format!(
            "{spelt} was retired: {} (docs/results). Its code is at commit {LAST_COMMIT}",
            self.why
        )
    }
}

/// Every retired option.
pub const RETIRED: &[RetiredOption] = &[
    RetiredOption {
        section: "planner",
        key: "residual_decoding",
        flag: Some("residual-decoding"),
        paper: PaperValue::False,
        why: "31.0 % against Alg. 1's 71.8 % at 1000 demonstrations",
    },
    RetiredOption {
        section: "train",
        key: "own_prediction_fraction",
        flag: Some("own-prediction-fraction"),
        paper: PaperValue::Number(0.0),
        why: "it left READ's gap to its retrieval where it was",
    },
    RetiredOption {
        section: "train",
        key: "vae_linear",
        flag: Some("vae-linear"),
        paper: PaperValue::False,
        why: "the linear VAE halved the retrievals at 1000 demonstrations",
    },
    RetiredOption {
        section: "train",
        key: "vae_standardise",
        flag: Some("vae-standardise"),
        paper: PaperValue::False,
        why: "standardised poses were within the seed spread, and worse at 1000 demonstrations",
    },
    RetiredOption {
        section: "train",
        key: "reverse_standardise",
        flag: Some("reverse-standardise"),
        paper: PaperValue::False,
        why: "standardised poses were within the seed spread, and worse at 1000 demonstrations",
    },
    RetiredOption {
        section: "train",
        key: "depth_loss_weight",
        flag: Some("depth-loss-weight"),
        paper: PaperValue::Number(1.0),
        why: "a heavier depth term lost episodes",
    },
    RetiredOption {
        section: "train",
        key: "contact_loss_weight",
        flag: Some("contact-loss-weight"),
        paper: PaperValue::Number(0.0),
        why: "weighting the poses around the grasps lost episodes",
    },
    RetiredOption {
        section: "networks.vae",
        key: "codec",
        flag: None,
        paper: PaperValue::Name("transformer"),
        why: "the linear VAE halved the retrievals at 1000 demonstrations",
    },
    RetiredOption {
        section: "networks.vae",
        key: "standardisation",
        flag: None,
        paper: PaperValue::Null,
        why: "standardised poses were within the seed spread, and worse at 1000 demonstrations",
    },
    RetiredOption {
        section: "networks.reverse",
        key: "standardisation",
        flag: None,
        paper: PaperValue::Null,
        why: "standardised poses were within the seed spread, and worse at 1000 demonstrations",
    },
];

/// The retired option behind `read-cli`'s `--flag`, if it is one.
pub fn by_flag(flag: &str) -> Option<&'static RetiredOption> {
    RETIRED.iter().find(|r| r.flag == Some(flag))
}

/// The retired training or planner option called `key` (a `read_rs.train` keyword).
pub fn by_key(key: &str) -> Option<&'static RetiredOption> {
    RETIRED.iter().find(|r| r.key == key && matches!(r.section, "planner" | "train"))
}

/// Removes from a saved file's JSON (`root`: the object holding the planner config under
/// `planner_key`, and `train` and `networks`) every retired key recorded at its paper
/// value; a key recorded at another value is an error naming it, since the code that would
/// honour it is gone.
pub fn strip(root: &mut Value, planner_key: &str) -> Result<(), String> {
    for option in RETIRED {
        let section = if option.section == "planner" { planner_key } else { option.section };
        let Some(object) = section_mut(root, section) else { continue };
        let Some(value) = object.get(option.key) else { continue };
        if !option.paper.matches(value) {
            let spelt = format!("{}.{} = {value}", option.section, option.key);
            return Err(option.message(&spelt));
        }
        object.remove(option.key);
    }
    Ok(())
}

fn section_mut<'a>(
    root: &'a mut Value,
    dotted: &str,
) -> Option<&'a mut serde_json::Map<String, Value>> {
    dotted.split('.').try_fold(root, |value, key| value.get_mut(key))?.as_object_mut()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_values_are_dropped_and_others_refused_by_name() {
        let mut old = serde_json::json!({
            "planner": { "residual_decoding": false, "seed": 0 },
            "train": { "depth_loss_weight": 1.0, "steps": 3 },
            "networks": { "vae": { "codec": "transformer" }, "reverse": {} },
        });
        strip(&mut old, "planner").unwrap();
        assert_eq!(
            old,
            serde_json::json!({
                "planner": { "seed": 0 },
                "train": { "steps": 3 },
                "networks": { "vae": {}, "reverse": {} },
            })
        );
        let mut used = serde_json::json!({ "train": { "vae_linear": true } });
        let e = strip(&mut used, "planner").unwrap_err();
        assert!(e.contains("train.vae_linear = true") && e.contains(LAST_COMMIT), "{e}");
        let mut standardised =
            serde_json::json!({ "networks": { "reverse": { "standardisation": { "mean": [] } } } });
        let e = strip(&mut standardised, "planner").unwrap_err();
        assert!(e.contains("networks.reverse.standardisation"), "{e}");
        // A checkpoint keeps the planner config under `config`.
        let mut checkpoint = serde_json::json!({ "config": { "residual_decoding": true } });
        assert!(strip(&mut checkpoint, "config").unwrap_err().contains("residual_decoding"));
    }

    #[test]
    fn flags_and_keys_find_their_options() {
        assert_eq!(by_flag("contact-loss-weight").unwrap().key, "contact_loss_weight");
        assert_eq!(by_key("residual_decoding").unwrap().section, "planner");
        assert!(by_key("codec").is_none(), "network fields are no keywords");
        assert!(by_flag("steps").is_none());
    }
}
