// The valveless report's only script: sorting the tables marked `sortable` by a click on a
// column head (numbers by their data-value), and filtering the rows of a table named by a
// `data-filter` input (its text) or select (its `data-kind`). Pages read fine without it.
"use strict";
function sortBy(table, column, th) {
  const body = table.tBodies[0];
  const ascending = !th.classList.contains("sorted-asc");
  for (const other of table.tHead.rows[0].cells) other.classList.remove("sorted-asc", "sorted-desc");
  th.classList.add(ascending ? "sorted-asc" : "sorted-desc");
  const key = (row) => {
    const c = row.cells[column];
    const v = c.dataset.value;
    return v === undefined ? c.textContent.trim().toLowerCase() : parseFloat(v);
  };
  const rows = Array.from(body.rows);
  rows.sort((a, b) => {
    const x = key(a), y = key(b);
    const order = x < y ? -1 : x > y ? 1 : 0;
    return ascending ? order : -order;
  });
  for (const row of rows) body.appendChild(row);
}
function applyFilters(table) {
  const controls = document.querySelectorAll(`[data-filter="${table.id}"]`);
  for (const row of table.tBodies[0].rows) {
    let shown = true;
    for (const control of controls) {
      const value = control.value.trim().toLowerCase();
      if (!value) continue;
      if (control.tagName === "SELECT") shown = shown && row.dataset.kind === value;
      else shown = shown && row.textContent.toLowerCase().includes(value);
    }
    row.classList.toggle("hidden", !shown);
  }
}
document.addEventListener("DOMContentLoaded", () => {
  for (const table of document.querySelectorAll("table.sortable")) {
    Array.from(table.tHead.rows[0].cells).forEach((th, i) => th.addEventListener("click", () => sortBy(table, i, th)));
  }
  for (const control of document.querySelectorAll("[data-filter]")) {
    const table = document.getElementById(control.dataset.filter);
    control.addEventListener("input", () => applyFilters(table));
  }
});
