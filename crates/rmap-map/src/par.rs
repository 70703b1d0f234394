//! Parallel work on distinct elements of one slice.
//!
//! A store update touches many independent parts of a structure (the blocks of a hash
//! table, the bricks of an octree) that live in one `Vec`. Splitting the slice at the
//! jobs' median index, recursively, hands each rayon task a disjoint `&mut` part — no
//! locks, no `unsafe`, and the same result for any number of threads.

/// Below this many jobs a task runs them itself rather than splitting further.
const SEQUENTIAL_JOBS: usize = 64;

/// Run `work(&mut items[job.0], job)` for every job, in parallel on the current rayon
/// pool. `jobs` must be sorted by index with no index repeated or out of bounds (a job
/// breaking that is skipped). Returns the results in job order.
pub(crate) fn for_each_disjoint<T, J, R>(
    items: &mut [T],
    jobs: &[(usize, J)],
    work: &(impl Fn(&mut T, &J) -> R + Sync),
) -> Vec<R>
where
    T: Send,
    J: Sync,
    R: Send,
{
    // A job owns the one-element run at its index.
    let one = |job: &(usize, J)| job.0..job.0.saturating_add(1);
    for_each_disjoint_slice(items, jobs, &one, &|part: &mut [T], job: &(usize, J)| {
        work(&mut part[0], &job.1)
    })
}

/// Run `work(&mut items[range(job)], job)` for every job, in parallel on the current rayon
/// pool: [`for_each_disjoint`] for jobs that each own a run of the slice (a hash table's
/// blocks' slots in its value buffer). `jobs` must be sorted by their ranges' starts, the
/// ranges not overlapping (a job whose range leaves its part of the slice is skipped).
/// Returns the results in job order.
pub(crate) fn for_each_disjoint_slice<T, J, R>(
    items: &mut [T],
    jobs: &[J],
    range: &(impl Fn(&J) -> std::ops::Range<usize> + Sync),
    work: &(impl Fn(&mut [T], &J) -> R + Sync),
) -> Vec<R>
where
    T: Send,
    J: Sync,
    R: Send,
{
    let mut out = Vec::with_capacity(jobs.len());
    run_slices(items, 0, jobs, range, work, &mut out);
    out
}

fn run_slices<T: Send, J: Sync, R: Send>(
    items: &mut [T],
    base: usize,
    jobs: &[J],
    range: &(impl Fn(&J) -> std::ops::Range<usize> + Sync),
    work: &(impl Fn(&mut [T], &J) -> R + Sync),
    out: &mut Vec<R>,
) {
    if jobs.len() <= SEQUENTIAL_JOBS || rayon::current_num_threads() == 1 {
        for job in jobs {
            let r = range(job);
            let local = r.start.saturating_sub(base)..r.end.saturating_sub(base);
            if r.start >= base
                && let Some(part) = items.get_mut(local)
            {
                out.push(work(part, job));
            }
        }
        return;
    }
    let mid = jobs.len() / 2;
    let split = range(&jobs[mid]).start.saturating_sub(base).min(items.len());
    let (left_items, right_items) = items.split_at_mut(split);
    let (left_jobs, right_jobs) = jobs.split_at(mid);
    let mut right_out = Vec::with_capacity(right_jobs.len());
    rayon::join(
        || run_slices(left_items, base, left_jobs, range, work, out),
        || run_slices(right_items, base + split, right_jobs, range, work, &mut right_out),
    );
    out.append(&mut right_out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_sees_its_own_element_whatever_the_thread_count() {
        let jobs: Vec<(usize, u64)> = (0..5000).map(|i| (i * 3 + 1, i as u64)).collect();
        let run_with = |threads| {
            let mut items = vec![0u64; 15_010];
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let out = pool.install(|| {
                for_each_disjoint(&mut items, &jobs, &|x: &mut u64, j: &u64| {
                    *x += j + 1;
                    *j * 2
                })
            });
            (items, out)
        };
        let (items, out) = run_with(1);
        assert_eq!(out, jobs.iter().map(|j| j.1 * 2).collect::<Vec<_>>());
        for (i, j) in &jobs {
            assert_eq!(items[*i], j + 1);
        }
        assert_eq!(items.iter().filter(|&&x| x != 0).count(), jobs.len());
        assert_eq!(run_with(2), (items.clone(), out.clone()));
        assert_eq!(run_with(3), (items, out));
    }

    #[test]
    fn out_of_bounds_jobs_are_skipped() {
        let mut items = vec![0u8; 4];
        let out = for_each_disjoint(&mut items, &[(1, ()), (9, ())], &|x: &mut u8, _: &()| {
            *x = 1;
        });
        assert_eq!(out.len(), 1);
        assert_eq!(items, [0, 1, 0, 0]);
    }
    #[test]
    fn every_slice_job_sees_its_own_run_whatever_the_thread_count() {
        // Runs of 0-4 items with gaps, as a hash table's slots lie in its buffer.
        let mut jobs = Vec::new();
        let mut at = 0;
        for i in 0..3000usize {
            at += i % 3;
            jobs.push((at, i % 5, i as u64));
            at += i % 5;
        }
        let run_with = |threads| {
            let mut items = vec![0u64; at + 2];
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let out = pool.install(|| {
                for_each_disjoint_slice(
                    &mut items,
                    &jobs,
                    &|j: &(usize, usize, u64)| j.0..j.0 + j.1,
                    &|part: &mut [u64], j: &(usize, usize, u64)| {
                        part.iter_mut().for_each(|x| *x += j.2 + 1);
                        part.len()
                    },
                )
            });
            (items, out)
        };
        let (items, out) = run_with(1);
        assert_eq!(out, jobs.iter().map(|j| j.1).collect::<Vec<_>>());
        for &(start, len, id) in &jobs {
            assert!(items[start..start + len].iter().all(|&x| x == id + 1));
        }
        let covered: usize = jobs.iter().map(|j| j.1).sum();
        assert_eq!(items.iter().filter(|&&x| x != 0).count(), covered);
        assert_eq!(run_with(2), (items.clone(), out.clone()));
        assert_eq!(run_with(3), (items, out));
    }
}
