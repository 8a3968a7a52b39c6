//! Shape checks shared by pipelines built from files and from code.

/// What a node does in the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// No input; produces frames.
    Source,
    /// One input; passes frames on.
    Operator,
    /// One input; consumes frames.
    Sink,
}

impl Role {
    /// Lower-case name for messages and docs.
    pub fn name(self) -> &'static str {
        match self {
            Role::Source => "source",
            Role::Operator => "operator",
            Role::Sink => "sink",
        }
    }
}

/// A shape problem, located by node index and the key at fault.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct GraphIssue {
    /// Index of the node at fault (`None`: the pipeline as a whole).
    pub node: Option<usize>,
    /// The key at fault (`id` or `inputs`).
    pub key: &'static str,
    /// What is wrong.
    pub message: String,
}

/// One node as the checks see it.
pub(crate) struct GraphNode<'a> {
    pub id: &'a str,
    pub role: Role,
    pub inputs: &'a [String],
}

/// Check ids, inputs and acyclicity; return the nodes in topological order.
pub(crate) fn check_graph(nodes: &[GraphNode<'_>]) -> Result<Vec<usize>, GraphIssue> {
    let issue = |node: usize, key: &'static str, message: String| GraphIssue {
        node: Some(node),
        key,
        message,
    };
    let mut index = std::collections::HashMap::new();
    for (i, n) in nodes.iter().enumerate() {
        if n.id.is_empty() {
            return Err(issue(i, "id", "node id must not be empty".into()));
        }
        if index.insert(n.id, i).is_some() {
            return Err(issue(i, "id", format!("duplicate node id '{}'", n.id)));
        }
    }
    if !nodes.iter().any(|n| n.role == Role::Source) {
        return Err(GraphIssue {
            node: None,
            key: "node",
            message: "the pipeline has no source".into(),
        });
    }
    let mut producer_of = vec![usize::MAX; nodes.len()];
    for (i, n) in nodes.iter().enumerate() {
        match (n.role, n.inputs.len()) {
            (Role::Source, 0) => continue,
            (Role::Source, _) => {
                return Err(issue(
                    i,
                    "inputs",
                    format!("'{}' is a source and takes no inputs", n.id),
                ))
            }
            (_, 1) => {}
            (role, count) => {
                return Err(issue(
                    i,
                    "inputs",
                    format!(
                        "'{}' is {} {} and needs exactly one input, got {count}",
                        n.id,
                        article(role),
                        role.name()
                    ),
                ))
            }
        }
        let input = &n.inputs[0];
        let Some(&p) = index.get(input.as_str()) else {
            return Err(issue(
                i,
                "inputs",
                format!("input '{input}' is not a node of this pipeline"),
            ));
        };
        if nodes[p].role == Role::Sink {
            return Err(issue(
                i,
                "inputs",
                format!("input '{input}' is a sink and has no output"),
            ));
        }
        producer_of[i] = p;
    }
    // Kahn's algorithm over the single-input graph; what is left over is a cycle.
    let mut consumers = vec![Vec::new(); nodes.len()];
    for (i, &p) in producer_of.iter().enumerate() {
        if p != usize::MAX {
            consumers[p].push(i);
        }
    }
    let mut order: Vec<usize> = (0..nodes.len()).filter(|&i| producer_of[i] == usize::MAX).collect();
    let mut head = 0;
    while head < order.len() {
        let n = order[head];
        head += 1;
        order.extend(consumers[n].iter().copied());
    }
    if order.len() < nodes.len() {
        let stuck = (0..nodes.len()).find(|i| !order.contains(i)).unwrap();
        return Err(issue(
            stuck,
            "inputs",
            format!("node '{}' is part of a cycle", nodes[stuck].id),
        ));
    }
    Ok(order)
}

fn article(role: Role) -> &'static str {
    match role {
        Role::Operator => "an",
        _ => "a",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node<'a>(id: &'a str, role: Role, inputs: &'a [String]) -> GraphNode<'a> {
        GraphNode { id, role, inputs }
    }

    #[test]
    fn finds_cycles_unknown_inputs_and_orders_topologically() {
        let a = vec!["c".to_string()];
        let b = vec!["a".to_string()];
        let c = vec!["b".to_string()];
        let none: Vec<String> = vec![];
        let s = vec!["src".to_string()];
        let nodes = [
            node("src", Role::Source, &none),
            node("a", Role::Operator, &a),
            node("b", Role::Operator, &b),
            node("c", Role::Operator, &c),
        ];
        let err = check_graph(&nodes).unwrap_err();
        assert_eq!((err.node, err.key), (Some(1), "inputs"));
        assert!(err.message.contains("cycle"), "{}", err.message);

        let ok = [node("sink", Role::Sink, &s), node("src", Role::Source, &none)];
        assert_eq!(check_graph(&ok).unwrap(), vec![1, 0]);

        let bad = vec!["nope".to_string()];
        let unknown = [node("src", Role::Source, &none), node("k", Role::Sink, &bad)];
        assert!(check_graph(&unknown).unwrap_err().message.contains("'nope'"));
    }
}
