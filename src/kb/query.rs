//! SPARQL 1.1 over the union of all graphs, and the output formats of `asmkb query`.

use oxigraph::io::{RdfFormat, RdfSerializer};
use oxigraph::model::{Term, Triple};
use oxigraph::sparql::results::{QueryResultsFormat, QueryResultsSerializer};
use oxigraph::sparql::{QueryResults, SparqlEvaluator, Variable};
use oxigraph::store::Store;

use super::KbError;
use crate::diag::Location;
use crate::vocab;

/// A query's answer, materialized (answers are small next to the KB).
#[derive(Debug, Clone, PartialEq)]
pub enum QueryAnswer {
    Solutions {
        variables: Vec<String>,
        rows: Vec<Vec<Option<Term>>>,
    },
    Boolean(bool),
    Graph(Vec<Triple>),
}

/// How a query's answer is written (`asmkb query --format`): our names and
/// oxigraph CLI's (`json`, `srj`, `xml`, `srx`, `csv`, `tsv`, `ttl`, `nt`, `jsonld`,
/// `rdf`) or a media type (`application/sparql-results+json`, `text/turtle`, ...).
///
/// SELECT and ASK answer results (table, JSON, XML, CSV, TSV); CONSTRUCT and DESCRIBE
/// a graph (Turtle, N-Triples, JSON-LD, RDF/XML). `table` is Turtle for a graph,
/// `json` JSON-LD and `xml` RDF/XML; the other formats of one kind are an error on the
/// other ([`QueryFormat::check`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueryFormat {
    /// Aligned columns with prefixed names, for people (a graph: Turtle).
    Table,
    /// SPARQL 1.1 Query Results JSON (a graph: JSON-LD).
    Json,
    /// SPARQL Query Results XML (a graph: RDF/XML).
    Xml,
    /// SPARQL 1.1 Query Results CSV.
    Csv,
    /// SPARQL 1.1 Query Results TSV.
    Tsv,
    /// Turtle (graphs).
    Turtle,
    /// N-Triples (graphs).
    NTriples,
    /// JSON-LD (graphs).
    JsonLd,
    /// RDF/XML (graphs).
    RdfXml,
}

/// The format names of results, for hints.
pub const RESULT_FORMATS: &str = "table, json, xml, csv or tsv";
/// The format names of graphs, for hints.
pub const GRAPH_FORMATS: &str =
    "ttl, nt, jsonld or rdf (table is Turtle, json JSON-LD, xml RDF/XML)";

impl QueryFormat {
    /// Parses a `--format` value (case-insensitive): a name or a media type.
    pub fn parse(s: &str) -> Result<QueryFormat, String> {
        use QueryFormat::*;
        let name = s.trim().to_ascii_lowercase();
        let f = match name.as_str() {
            "table" | "text" => Some(Table),
            "json" | "srj" => Some(Json),
            "xml" | "srx" => Some(Xml),
            "csv" => Some(Csv),
            "tsv" => Some(Tsv),
            "ttl" | "turtle" => Some(Turtle),
            "nt" | "ntriples" | "n-triples" => Some(NTriples),
            "jsonld" | "json-ld" => Some(JsonLd),
            "rdf" | "rdfxml" | "rdf-xml" | "owl" => Some(RdfXml),
            m if m.contains('/') => {
                let subtype = m.split(';').next().unwrap_or(m).trim();
                match subtype {
                    "application/json" => Some(Json),
                    "application/xml" | "text/xml" => Some(Xml),
                    _ => match QueryResultsFormat::from_media_type(subtype) {
                        Some(QueryResultsFormat::Json) => Some(Json),
                        Some(QueryResultsFormat::Xml) => Some(Xml),
                        Some(QueryResultsFormat::Csv) if subtype.ends_with("csv") => Some(Csv),
                        Some(QueryResultsFormat::Tsv) => Some(Tsv),
                        _ => match RdfFormat::from_media_type(subtype) {
                            Some(RdfFormat::Turtle) => Some(Turtle),
                            Some(RdfFormat::NTriples) => Some(NTriples),
                            Some(RdfFormat::JsonLd { .. }) => Some(JsonLd),
                            Some(RdfFormat::RdfXml) => Some(RdfXml),
                            _ => None,
                        },
                    },
                }
            }
            _ => None,
        };
        f.ok_or_else(|| {
            format!(
                "unknown format `{s}`: results are {RESULT_FORMATS}; graphs (CONSTRUCT, DESCRIBE) {GRAPH_FORMATS}; or a media type such as text/turtle"
            )
        })
    }

    /// The format's name as `--format` takes it.
    pub fn name(self) -> &'static str {
        match self {
            QueryFormat::Table => "table",
            QueryFormat::Json => "json",
            QueryFormat::Xml => "xml",
            QueryFormat::Csv => "csv",
            QueryFormat::Tsv => "tsv",
            QueryFormat::Turtle => "ttl",
            QueryFormat::NTriples => "nt",
            QueryFormat::JsonLd => "jsonld",
            QueryFormat::RdfXml => "rdf",
        }
    }

    /// The serializer of SELECT and ASK results (`None`: the table, or a graph format).
    pub(super) fn results(self) -> Option<QueryResultsFormat> {
        match self {
            QueryFormat::Json => Some(QueryResultsFormat::Json),
            QueryFormat::Xml => Some(QueryResultsFormat::Xml),
            QueryFormat::Csv => Some(QueryResultsFormat::Csv),
            QueryFormat::Tsv => Some(QueryResultsFormat::Tsv),
            _ => None,
        }
    }

    /// The serializer of CONSTRUCT and DESCRIBE answers (`None`: CSV or TSV).
    pub(super) fn graph(self) -> Option<RdfFormat> {
        match self {
            QueryFormat::Table | QueryFormat::Turtle => Some(RdfFormat::Turtle),
            QueryFormat::NTriples => Some(RdfFormat::NTriples),
            QueryFormat::Json | QueryFormat::JsonLd => Some(RdfFormat::JsonLd {
                profile: oxigraph::io::JsonLdProfileSet::empty(),
            }),
            QueryFormat::Xml | QueryFormat::RdfXml => Some(RdfFormat::RdfXml),
            QueryFormat::Csv | QueryFormat::Tsv => None,
        }
    }

    fn for_results(self) -> bool {
        self == QueryFormat::Table || self.results().is_some()
    }

    /// Whether this format can write the answer of a query of `form`; the error names
    /// the formats that can.
    pub fn check(self, form: QueryForm) -> Result<(), KbError> {
        let graph = matches!(form, QueryForm::Construct | QueryForm::Describe);
        let ok = if graph {
            self.graph().is_some()
        } else {
            self.for_results()
        };
        if ok {
            return Ok(());
        }
        let (what, formats) = if graph {
            ("a graph", GRAPH_FORMATS)
        } else {
            ("results", RESULT_FORMATS)
        };
        Err(KbError::QueryFormat {
            message: format!(
                "--format {} cannot write the answer of a {} query, which is {what}",
                self.name(),
                form.keyword()
            ),
            hint: format!("for {what} use --format {formats}"),
        })
    }
}

/// What a query answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueryForm {
    Select,
    Ask,
    Construct,
    Describe,
}

impl QueryForm {
    pub fn keyword(self) -> &'static str {
        match self {
            QueryForm::Select => "SELECT",
            QueryForm::Ask => "ASK",
            QueryForm::Construct => "CONSTRUCT",
            QueryForm::Describe => "DESCRIBE",
        }
    }
}

/// What a parsed query is and whether it can see what reasoning adds to the store.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueryScope {
    pub form: QueryForm,
    /// The query names a derived predicate or graph, or could match one (a variable
    /// predicate or graph, a negated property set, DESCRIBE).
    pub sees_derived: bool,
}

/// Parses `q` with `prefixes` and tells its form and whether it can see a triple whose
/// predicate `derived` accepts, or a graph of `graphs`. Conservative: anything that
/// could match an arbitrary predicate sees them.
pub(super) fn scope(
    q: &str,
    prefixes: &[(String, String)],
    derived: &dyn Fn(&str) -> bool,
    graphs: &[&str],
) -> Result<QueryScope, KbError> {
    use spargebra::Query;
    let mut parser = spargebra::SparqlParser::new();
    for (p, iri) in prefixes {
        parser = match parser.clone().with_prefix(p.clone(), iri.clone()) {
            Ok(p) => p,
            Err(_) => parser,
        };
    }
    let query = parser
        .parse_query(q)
        .map_err(|e| syntax_error(&e.to_string(), q))?;
    let mut s = Scan {
        derived,
        graphs,
        sees: false,
    };
    let (form, dataset, pattern) = match &query {
        Query::Select {
            dataset, pattern, ..
        } => (QueryForm::Select, dataset, pattern),
        Query::Ask {
            dataset, pattern, ..
        } => (QueryForm::Ask, dataset, pattern),
        Query::Construct {
            dataset, pattern, ..
        } => (QueryForm::Construct, dataset, pattern),
        Query::Describe {
            dataset, pattern, ..
        } => {
            // a description is every triple about a resource
            s.sees = true;
            (QueryForm::Describe, dataset, pattern)
        }
    };
    if let Some(d) = dataset {
        for g in d.default.iter().chain(d.named.iter().flatten()) {
            s.graph(g.as_str());
        }
    }
    s.pattern(pattern);
    Ok(QueryScope {
        form,
        sees_derived: s.sees,
    })
}

struct Scan<'a> {
    derived: &'a dyn Fn(&str) -> bool,
    graphs: &'a [&'a str],
    sees: bool,
}

impl Scan<'_> {
    fn graph(&mut self, g: &str) {
        if self.graphs.contains(&g) {
            self.sees = true;
        }
    }

    fn predicate(&mut self, p: &spargebra::term::NamedNodePattern) {
        use spargebra::term::NamedNodePattern;
        match p {
            NamedNodePattern::NamedNode(n) => {
                if (self.derived)(n.as_str()) {
                    self.sees = true;
                }
            }
            NamedNodePattern::Variable(_) => self.sees = true,
        }
    }

    fn path(&mut self, p: &spargebra::algebra::PropertyPathExpression) {
        use spargebra::algebra::PropertyPathExpression as P;
        match p {
            P::NamedNode(n) => {
                if (self.derived)(n.as_str()) {
                    self.sees = true;
                }
            }
            P::Reverse(a) | P::ZeroOrMore(a) | P::OneOrMore(a) | P::ZeroOrOne(a) => self.path(a),
            P::Sequence(a, b) | P::Alternative(a, b) => {
                self.path(a);
                self.path(b);
            }
            // `!p` matches every other predicate, the derived ones too
            P::NegatedPropertySet(_) => self.sees = true,
        }
    }

    fn pattern(&mut self, g: &spargebra::algebra::GraphPattern) {
        use spargebra::algebra::GraphPattern as G;
        use spargebra::term::NamedNodePattern;
        if self.sees {
            return;
        }
        match g {
            G::Bgp { patterns } => {
                for t in patterns {
                    self.predicate(&t.predicate);
                }
            }
            G::Path { path, .. } => self.path(path),
            G::Join { left, right }
            | G::Union { left, right }
            | G::Minus { left, right }
            | G::Lateral { left, right } => {
                self.pattern(left);
                self.pattern(right);
            }
            G::LeftJoin {
                left,
                right,
                expression,
            } => {
                self.pattern(left);
                self.pattern(right);
                if let Some(e) = expression {
                    self.expr(e);
                }
            }
            G::Filter { expr, inner } => {
                self.expr(expr);
                self.pattern(inner);
            }
            G::Graph { name, inner } => {
                match name {
                    NamedNodePattern::NamedNode(n) => self.graph(n.as_str()),
                    NamedNodePattern::Variable(_) => self.sees = true,
                }
                self.pattern(inner);
            }
            G::Extend {
                inner, expression, ..
            } => {
                self.expr(expression);
                self.pattern(inner);
            }
            G::Values { .. } => {}
            G::OrderBy { inner, expression } => {
                for o in expression {
                    match o {
                        spargebra::algebra::OrderExpression::Asc(e)
                        | spargebra::algebra::OrderExpression::Desc(e) => self.expr(e),
                    }
                }
                self.pattern(inner);
            }
            G::Project { inner, .. }
            | G::Distinct { inner }
            | G::Reduced { inner }
            | G::Slice { inner, .. } => self.pattern(inner),
            G::Group {
                inner, aggregates, ..
            } => {
                for (_, a) in aggregates {
                    if let spargebra::algebra::AggregateExpression::FunctionCall { expr, .. } = a {
                        self.expr(expr);
                    }
                }
                self.pattern(inner);
            }
            // no service handler is installed: a SERVICE fails or (SILENT) is empty
            G::Service { inner, .. } => self.pattern(inner),
        }
    }

    fn expr(&mut self, e: &spargebra::algebra::Expression) {
        use spargebra::algebra::Expression as E;
        match e {
            E::Exists(p) => self.pattern(p),
            E::Or(a, b)
            | E::And(a, b)
            | E::Equal(a, b)
            | E::SameTerm(a, b)
            | E::Greater(a, b)
            | E::GreaterOrEqual(a, b)
            | E::Less(a, b)
            | E::LessOrEqual(a, b)
            | E::Add(a, b)
            | E::Subtract(a, b)
            | E::Multiply(a, b)
            | E::Divide(a, b) => {
                self.expr(a);
                self.expr(b);
            }
            E::UnaryPlus(a) | E::UnaryMinus(a) | E::Not(a) => self.expr(a),
            E::If(a, b, c) => {
                self.expr(a);
                self.expr(b);
                self.expr(c);
            }
            E::In(a, l) => {
                self.expr(a);
                for x in l {
                    self.expr(x);
                }
            }
            E::Coalesce(l) | E::FunctionCall(_, l) => {
                for x in l {
                    self.expr(x);
                }
            }
            E::NamedNode(_) | E::Literal(_) | E::Variable(_) | E::Bound(_) => {}
        }
    }
}

/// A parser built with `prefixes` (an invalid IRI is skipped: the query then reports
/// the prefix as undeclared).
pub(super) fn evaluator(mut ev: SparqlEvaluator, prefixes: &[(String, String)]) -> SparqlEvaluator {
    for (p, iri) in prefixes {
        ev = match ev.clone().with_prefix(p.clone(), iri.clone()) {
            Ok(e) => e,
            Err(_) => ev,
        };
    }
    ev
}

/// The predeclared prefixes, for the internal queries.
fn predeclared(mission_ns: Option<&str>) -> Vec<(String, String)> {
    let mut v: Vec<(String, String)> = vocab::PREFIXES
        .iter()
        .map(|(p, i)| (p.to_string(), i.to_string()))
        .collect();
    if let Some(ns) = mission_ns {
        v.push(("m".into(), ns.into()));
    }
    v
}

pub(super) fn run(
    store: &Store,
    q: &str,
    mission_ns: Option<&str>,
) -> Result<QueryAnswer, KbError> {
    let ev = evaluator(SparqlEvaluator::new(), &predeclared(mission_ns));
    let mut prepared = ev
        .parse_query(q)
        .map_err(|e| syntax_error(&e.to_string(), q))?;
    prepared.dataset_mut().set_default_graph_as_union();
    let results = prepared
        .on_store(store)
        .execute()
        .map_err(|e| KbError::QueryEvaluation(e.to_string()))?;
    Ok(match results {
        QueryResults::Boolean(b) => QueryAnswer::Boolean(b),
        QueryResults::Solutions(sols) => {
            let variables: Vec<String> = sols
                .variables()
                .iter()
                .map(|v| v.as_str().to_string())
                .collect();
            let mut rows = Vec::new();
            for s in sols {
                let s = s.map_err(|e| KbError::QueryEvaluation(e.to_string()))?;
                rows.push(s.values().to_vec());
            }
            QueryAnswer::Solutions { variables, rows }
        }
        QueryResults::Graph(triples) => {
            let mut out = Vec::new();
            for t in triples {
                out.push(t.map_err(|e| KbError::QueryEvaluation(e.to_string()))?);
            }
            QueryAnswer::Graph(out)
        }
    })
}

/// A syntax error as one line: peg's errors print as `error at 1:8: expected one of
/// ...` with the whole set of tokens the grammar could take there, which is read here
/// into what is at the position (an undeclared prefix, an unexpected token or the end
/// of the query) and a hint; `q` is the query, to name what is there.
pub(super) fn syntax_error(msg: &str, q: &str) -> KbError {
    let mut loc = Location::new("<query>", 1, 1);
    let mut expected = msg.to_string();
    // `error at L:C: expected one of ...`
    let mut at = None;
    if let Some(rest) = msg.strip_prefix("error at ")
        && let Some((pos, tail)) = rest.split_once(": ")
        && let Some((l, c)) = pos.split_once(':')
        && let (Ok(l), Ok(c)) = (l.parse::<usize>(), c.parse::<usize>())
    {
        loc = Location::new("<query>", l, c);
        expected = tail.to_string();
        at = Some((l, c));
    }
    let line_text = at.and_then(|(l, _)| q.lines().nth(l.saturating_sub(1)));
    let chars: Vec<char> = line_text.map(|t| t.chars().collect()).unwrap_or_default();
    let col = at.map(|(_, c)| c.saturating_sub(1)).unwrap_or(0);
    let name_char = |c: char| c.is_alphanumeric() || matches!(c, '_' | '-' | ':' | '.');
    if expected.contains("Prefix not found") {
        // the position is just after the prefixed name
        let mut start = col.min(chars.len());
        while start > 0 && name_char(chars[start - 1]) {
            start -= 1;
        }
        let name: String = chars[start..col.min(chars.len())].iter().collect();
        let prefix = name.split(':').next().unwrap_or("").trim_start_matches('.');
        loc = Location::new("<query>", loc.line, start + 1);
        return KbError::QuerySyntax {
            loc,
            message: format!("the prefix `{prefix}:` is not declared"),
            hint: format!(
                "declare it with `PREFIX {prefix}: <IRI>` before SELECT; asm:, kb:, rdf:, rdfs:, owl:, xsd:, the prefixes of the loaded Turtle files (and m: with --mission) are predeclared"
            ),
        };
    }
    let rest: String = chars.get(col..).unwrap_or(&[]).iter().collect();
    let rest = rest.trim_end();
    let last_line = q.lines().count().max(1);
    let message = if rest.is_empty() && at.is_none_or(|(l, _)| l >= last_line) {
        "unexpected end of the query".to_string()
    } else if rest.is_empty() {
        "unexpected end of the line".to_string()
    } else {
        let token: String = match rest.chars().next() {
            Some(c) if name_char(c) || c == '?' || c == '$' => rest
                .chars()
                .take_while(|c| name_char(*c) || matches!(c, '?' | '$'))
                .take(40)
                .collect(),
            Some(c) => c.to_string(),
            None => String::new(),
        };
        format!("unexpected `{token}`")
    };
    // peg's set of what the grammar could take at its farthest position is long and
    // often names alternatives far from the mistake: it is left out
    KbError::QuerySyntax {
        loc,
        message,
        hint: "check the query at this position: a pattern is subject, predicate and object, patterns are separated by `.`, and every bracket and quote is closed".into(),
    }
}

/// Renders a term with the predeclared prefixes, for people.
pub fn term_to_short(t: &Term, mission_ns: Option<&str>) -> String {
    match t {
        Term::NamedNode(n) => vocab::compact(n.as_str(), mission_ns),
        Term::BlankNode(b) => format!("_:{}", b.as_str()),
        Term::Literal(l) => {
            let dt = l.datatype().as_str();
            if l.language().is_some() {
                l.to_string()
            } else if dt == format!("{}string", vocab::XSD)
                || dt == format!("{}integer", vocab::XSD)
                || dt == format!("{}decimal", vocab::XSD)
                || dt == format!("{}boolean", vocab::XSD)
            {
                l.value().to_string()
            } else {
                format!("\"{}\"^^{}", l.value(), vocab::compact(dt, mission_ns))
            }
        }
        #[allow(unreachable_patterns)]
        other => other.to_string(),
    }
}

pub(super) fn format(
    answer: &QueryAnswer,
    format: QueryFormat,
    prefixes: &[(String, String)],
    mission_ns: Option<&str>,
) -> Result<String, KbError> {
    let out_err = |e: std::io::Error| KbError::Output(e.to_string());
    let form = match answer {
        QueryAnswer::Boolean(_) => QueryForm::Ask,
        QueryAnswer::Solutions { .. } => QueryForm::Select,
        QueryAnswer::Graph(_) => QueryForm::Construct,
    };
    format.check(form)?;
    match (answer, format.results()) {
        (QueryAnswer::Boolean(b), None) => Ok(format!("{b}\n")),
        (QueryAnswer::Boolean(b), Some(f)) => {
            let buf = QueryResultsSerializer::from_format(f)
                .serialize_boolean_to_writer(Vec::new(), *b)
                .map_err(out_err)?;
            Ok(String::from_utf8_lossy(&buf).into_owned())
        }
        (QueryAnswer::Solutions { variables, rows }, None) => {
            Ok(table(variables, rows, mission_ns))
        }
        (QueryAnswer::Solutions { variables, rows }, Some(f)) => {
            let vars: Vec<Variable> = variables.iter().map(Variable::new_unchecked).collect();
            let mut ser = QueryResultsSerializer::from_format(f)
                .serialize_solutions_to_writer(Vec::new(), vars.clone())
                .map_err(out_err)?;
            for row in rows {
                ser.serialize(
                    vars.iter()
                        .zip(row)
                        .filter_map(|(v, t)| t.as_ref().map(|t| (v.as_ref(), t.as_ref()))),
                )
                .map_err(out_err)?;
            }
            let buf = ser.finish().map_err(out_err)?;
            let mut s = String::from_utf8_lossy(&buf).into_owned();
            if !s.ends_with('\n') {
                s.push('\n');
            }
            Ok(s)
        }
        (QueryAnswer::Graph(triples), _) => {
            let mut w = graph_serializer(format, prefixes).for_writer(Vec::new());
            for t in triples {
                w.serialize_triple(t).map_err(out_err)?;
            }
            let buf = w.finish().map_err(out_err)?;
            let mut s = String::from_utf8_lossy(&buf).into_owned();
            if !s.ends_with('\n') {
                s.push('\n');
            }
            Ok(s)
        }
    }
}

/// The serializer of a graph answer in `format` (checked by [`QueryFormat::check`];
/// Turtle otherwise), with `prefixes` where the format has them.
pub(super) fn graph_serializer(
    format: QueryFormat,
    prefixes: &[(String, String)],
) -> RdfSerializer {
    let mut ser = RdfSerializer::from_format(format.graph().unwrap_or(RdfFormat::Turtle));
    for (p, iri) in prefixes {
        ser = match ser.clone().with_prefix(p.clone(), iri.clone()) {
            Ok(s) => s,
            Err(_) => ser,
        };
    }
    ser
}

pub(super) fn table(variables: &[String], rows: &[Vec<Option<Term>>], ns: Option<&str>) -> String {
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            r.iter()
                .map(|t| t.as_ref().map(|t| term_to_short(t, ns)).unwrap_or_default())
                .collect()
        })
        .collect();
    let mut widths: Vec<usize> = variables.iter().map(|v| v.chars().count() + 1).collect();
    for r in &cells {
        for (i, c) in r.iter().enumerate() {
            widths[i] = widths[i].max(c.chars().count());
        }
    }
    let mut out = String::new();
    let line = |out: &mut String, vals: Vec<String>| {
        let padded: Vec<String> = vals
            .iter()
            .zip(&widths)
            .map(|(v, w)| format!("{v:<w$}", w = *w))
            .collect();
        out.push_str(padded.join("  ").trim_end());
        out.push('\n');
    };
    line(
        &mut out,
        variables.iter().map(|v| format!("?{v}")).collect(),
    );
    line(&mut out, widths.iter().map(|w| "-".repeat(*w)).collect());
    for r in cells {
        line(&mut out, r);
    }
    out.push_str(&format!(
        "({} row{})\n",
        rows.len(),
        if rows.len() == 1 { "" } else { "s" }
    ));
    out
}
