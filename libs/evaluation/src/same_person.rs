//! One person under several ground-truth ids.
//!
//! MOTChallenge ground truth gives a person who walks out of view and comes back a
//! new id (PETS09 S2L1 has 19 ids for 10 people). A following task scored by its id
//! alone then counts the person's return as "target absent": following them again,
//! which is what a robot should do, is scored as a wrong target. A people file
//! (`tests/data/pets09_s2l1_people.txt`, made by eye) names the ids that are one
//! person; [`person_labels`] makes one target of them, for scoring only (a run is
//! still started on the task id's first box and sees no labels after it).
//!
//! Format: one person per line, their ids separated by spaces; `#` starts a comment.
//! Ids not listed are one person each.

use std::path::Path;

use crate::target_labels::{mot_gt, LabelError, TargetLabels};

/// Which ground-truth ids are the same person.
#[derive(Debug, Clone, PartialEq)]
pub struct People {
    path: String,
    groups: Vec<Vec<u64>>,
}

impl People {
    pub fn load(path: &Path) -> Result<People, LabelError> {
        let text = std::fs::read_to_string(path).map_err(|source| LabelError::File { path: path.display().to_string(), source })?;
        People::parse(&text, &path.display().to_string())
    }

    /// `path` names the text in errors.
    pub fn parse(text: &str, path: &str) -> Result<People, LabelError> {
        let mut groups: Vec<Vec<u64>> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or_default().trim();
            if line.is_empty() {
                continue;
            }
            let err = |reason: String| LabelError::Line { path: path.to_string(), line: i + 1, reason };
            let ids: Vec<u64> =
                line.split_whitespace().map(|t| t.parse().map_err(|_| err(format!("{t:?} is not a ground-truth id")))).collect::<Result<_, _>>()?;
            for (k, id) in ids.iter().enumerate() {
                if groups.iter().flatten().chain(&ids[..k]).any(|x| x == id) {
                    return Err(err(format!("id {id} is listed twice: an id is one person")));
                }
            }
            groups.push(ids);
        }
        Ok(People { path: path.to_string(), groups })
    }

    /// Every listed person's ids, in the file's order.
    pub fn groups(&self) -> &[Vec<u64>] {
        &self.groups
    }

    /// The ids that are the same person as `id`, itself included, in the file's order
    /// (`[id]` where the file does not list it).
    pub fn ids_of(&self, id: u64) -> Vec<u64> {
        self.groups.iter().find(|g| g.contains(&id)).cloned().unwrap_or_else(|| vec![id])
    }
}

/// The labels of the person `id` is, under every id the people file gives them: a
/// frame is theirs where any of those ids is counted, and ignored (flag 0) where one
/// is ignored and none is counted. Two of the ids counted in one frame are two
/// people: an error naming the people file, the ids and the frame.
pub fn person_labels(gt: &Path, people: &People, id: u64) -> Result<TargetLabels, LabelError> {
    let ids = people.ids_of(id);
    let mut merged = TargetLabels { frames: Vec::new(), ignored: Default::default() };
    let mut owner: Vec<Option<u64>> = Vec::new();
    for &i in &ids {
        let l = mot_gt(gt, i).map_err(|e| LabelError::Content { path: people.path.clone(), reason: format!("id {i}: {e}") })?;
        if merged.frames.len() < l.frames.len() {
            merged.frames.resize(l.frames.len(), None);
            owner.resize(l.frames.len(), None);
        }
        for (f, b) in l.frames.iter().enumerate() {
            let Some(b) = b else { continue };
            if let Some(other) = owner[f] {
                return Err(LabelError::Content {
                    path: people.path.clone(),
                    reason: format!("ids {other} and {i} are both counted at frame {} of {}: two people, not one", f + 1, gt.display()),
                });
            }
            merged.frames[f] = Some(*b);
            owner[f] = Some(i);
        }
        merged.ignored.extend(l.ignored);
    }
    merged.ignored.retain(|f| merged.frames.get(*f).copied().flatten().is_none());
    Ok(merged)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpf_proto::BBox;

    /// A ground-truth file of the test's own, removed when dropped.
    struct GtFile(std::path::PathBuf);

    impl Drop for GtFile {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    fn gt_file(name: &str, text: &str) -> GtFile {
        let p = std::env::temp_dir().join(format!("rpf-same-person-{}-{name}-gt.txt", std::process::id()));
        std::fs::write(&p, text).unwrap();
        GtFile(p)
    }

    #[test]
    fn a_person_under_two_ids_is_one_target_and_an_unlisted_id_is_itself() {
        let people = People::parse("# comment\n3 1   # left, came back as 1\n\n", "people.txt").unwrap();
        assert_eq!(people.ids_of(1), vec![3, 1]);
        assert_eq!(people.ids_of(3), vec![3, 1]);
        assert_eq!(people.ids_of(2), vec![2]);
        // Id 3 in frames 1-2, id 1 in frames 4-5 (flag 0 in 5), id 2 alongside.
        let f = gt_file(
            "two_ids",
            "1,3,10,20,30,60,1,-1,-1,-1\n2,3,11,20,30,60,1,-1,-1,-1\n1,2,0,0,5,5,1,-1,-1,-1\n4,1,50,20,30,60,1,-1,-1,-1\n5,1,51,20,30,60,0,-1,-1,-1\n",
        );
        let gt = &f.0;
        let l = person_labels(gt, &people, 3).unwrap();
        assert_eq!(l.get(0), Some(BBox { x: 10.0, y: 20.0, w: 30.0, h: 60.0 }));
        assert_eq!(l.get(2), None, "frame 3: nobody of the person is annotated");
        assert_eq!(l.get(3), Some(BBox { x: 50.0, y: 20.0, w: 30.0, h: 60.0 }), "frame 4: the same person under id 1");
        assert!(l.is_ignored(4) && !l.is_ignored(3));
        assert_eq!(person_labels(gt, &people, 2).unwrap(), mot_gt(gt, 2).unwrap(), "an unlisted id is scored as before");
    }

    #[test]
    fn two_ids_seen_together_or_an_id_listed_twice_is_an_error_that_names_the_file() {
        let f = gt_file("together", "1,3,10,20,30,60,1,-1,-1,-1\n1,1,50,20,30,60,1,-1,-1,-1\n");
        let gt = &f.0;
        let people = People::parse("3 1\n", "people.txt").unwrap();
        let e = person_labels(gt, &people, 1).unwrap_err().to_string();
        assert!(e.contains("people.txt") && e.contains("ids 3 and 1") && e.contains("frame 1"), "{e}");
        for (text, what) in [("3 1\n1 4\n", "id 1 is listed twice"), ("3 3\n", "id 3 is listed twice"), ("3 x\n", "\"x\"")] {
            let e = People::parse(text, "people.txt").unwrap_err().to_string();
            assert!(e.contains("people.txt:") && e.contains(what), "{text:?}: {e}");
        }
        let e = person_labels(gt, &People::parse("3 9\n", "people.txt").unwrap(), 3).unwrap_err().to_string();
        assert!(e.contains("people.txt") && e.contains("id 9"), "{e}");
    }
}
