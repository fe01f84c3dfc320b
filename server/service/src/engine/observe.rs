//! The tracing spans of a training's phases, children of the RPC's span:
//! `alignment` (DTW, until the learner reports the aligned rows) and one `em`
//! span per candidate K (from its first EM iteration until the candidate is
//! scored), driven by the learner's progress events.
use lfd_learn::TrainEvent;
use tracing::Span;

/// Opens and closes the phase spans as the learner's events arrive.
pub(crate) struct TrainSpans {
    parent: Span,
    current: Option<(Option<usize>, Span)>,
    /// EM iterations seen, all candidates (and restarts) together.
    pub(crate) em_iterations: usize,
}

impl TrainSpans {
    /// Starts the `alignment` span under `parent`.
    pub(crate) fn start(parent: Span) -> Self {
        let alignment =
            tracing::info_span!(parent: &parent, "alignment", rows = tracing::field::Empty);
        Self {
            parent,
            current: Some((None, alignment)),
            em_iterations: 0,
        }
    }

    /// Follows one learner event.
    pub(crate) fn on(&mut self, ev: &TrainEvent) {
        match ev {
            TrainEvent::Aligned { rows } => {
                if let Some((None, s)) = self.current.take() {
                    s.record("rows", *rows);
                }
            }
            TrainEvent::EmIteration { components, .. } => {
                self.em_iterations += 1;
                if !matches!(&self.current, Some((Some(k), _)) if k == components) {
                    let span = tracing::info_span!(
                        parent: &self.parent,
                        "em",
                        components = *components,
                        iterations = tracing::field::Empty,
                        converged = tracing::field::Empty,
                        bic = tracing::field::Empty,
                    );
                    self.current = Some((Some(*components), span));
                }
            }
            TrainEvent::CandidateDone(score) => {
                if let Some((_, s)) = self.current.take() {
                    s.record("iterations", score.iterations);
                    s.record("converged", score.converged);
                    s.record("bic", score.bic);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_em_iterations_and_closes_each_phase() {
        let mut t = TrainSpans::start(Span::none());
        t.on(&TrainEvent::Aligned { rows: 10 });
        assert!(t.current.is_none(), "alignment closed");
        for k in [2, 3] {
            for i in 1..=4 {
                t.on(&TrainEvent::EmIteration {
                    components: k,
                    iteration: i,
                    mean_log_likelihood: 0.0,
                });
                assert_eq!(t.current.as_ref().map(|c| c.0), Some(Some(k)));
            }
            t.on(&TrainEvent::CandidateDone(lfd_learn::CriterionScore {
                components: k,
                log_likelihood: 0.0,
                bic: 0.0,
                aic: 0.0,
                iterations: 4,
                converged: true,
            }));
            assert!(t.current.is_none());
        }
        assert_eq!(t.em_iterations, 8);
    }
}
