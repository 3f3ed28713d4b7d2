// The run page's behaviour: zoom and pan through the SVG viewBox, the driven-path toggle, and
// the section panel filled from the page's embedded JSON. No libraries, no build step.
(function () {
  'use strict';
  var svg = document.getElementById('map');
  var dataEl = document.getElementById('run-data');
  if (!svg || !dataEl) {
    return;
  }
  var sections = JSON.parse(dataEl.textContent);
  var initial = svg.getAttribute('viewBox').split(/\s+/).map(Number);
  var view = initial.slice();

  function setView(v) {
    view = v;
    svg.setAttribute('viewBox', v.join(' '));
  }

  // Screen point to SVG user units.
  function toSvg(clientX, clientY) {
    var ctm = svg.getScreenCTM();
    if (!ctm) {
      return { x: view[0] + view[2] / 2, y: view[1] + view[3] / 2 };
    }
    var p = svg.createSVGPoint();
    p.x = clientX;
    p.y = clientY;
    var q = p.matrixTransform(ctm.inverse());
    return { x: q.x, y: q.y };
  }

  // Scales the view by `f` keeping the point (cx, cy) where it is.
  function zoom(f, cx, cy) {
    var w = view[2] * f;
    var h = view[3] * f;
    // Not closer than 20 cm across, not wider than ten stores.
    if (w < 0.2 || w > initial[2] * 10) {
      return;
    }
    setView([cx - (cx - view[0]) * f, cy - (cy - view[1]) * f, w, h]);
  }

  function zoomCentre(f) {
    zoom(f, view[0] + view[2] / 2, view[1] + view[3] / 2);
  }

  document.getElementById('zoom-in').addEventListener('click', function () { zoomCentre(0.8); });
  document.getElementById('zoom-out').addEventListener('click', function () { zoomCentre(1.25); });
  document.getElementById('zoom-reset').addEventListener('click', function () { setView(initial.slice()); });
  svg.addEventListener('wheel', function (e) {
    e.preventDefault();
    var p = toSvg(e.clientX, e.clientY);
    zoom(e.deltaY < 0 ? 0.8 : 1.25, p.x, p.y);
  }, { passive: false });

  // Drag to pan; a press that hardly moves stays a click.
  var drag = null;
  var dragged = false;
  svg.addEventListener('pointerdown', function (e) {
    if (e.button !== 0) {
      return;
    }
    drag = { x: e.clientX, y: e.clientY, view: view.slice(), id: e.pointerId };
    dragged = false;
  });
  svg.addEventListener('pointermove', function (e) {
    if (!drag) {
      return;
    }
    var dx = e.clientX - drag.x;
    var dy = e.clientY - drag.y;
    if (!dragged && Math.abs(dx) + Math.abs(dy) < 4) {
      return;
    }
    if (!dragged) {
      dragged = true;
      svg.setPointerCapture(drag.id);
      svg.classList.add('panning');
    }
    var ctm = svg.getScreenCTM();
    var scale = ctm ? 1 / ctm.a : 1;
    setView([drag.view[0] - dx * scale, drag.view[1] - dy * scale, drag.view[2], drag.view[3]]);
  });
  function endDrag() {
    drag = null;
    svg.classList.remove('panning');
  }
  svg.addEventListener('pointerup', endDrag);
  svg.addEventListener('pointercancel', endDrag);

  var toggle = document.getElementById('toggle-path');
  var path = document.getElementById('path');
  if (toggle && path) {
    toggle.addEventListener('change', function () {
      path.classList.toggle('hidden', !toggle.checked);
    });
  }

  function el(tag, cls, text) {
    var e = document.createElement(tag);
    if (cls) {
      e.className = cls;
    }
    if (text !== undefined) {
      e.textContent = text;
    }
    return e;
  }

  function pct(p) {
    return (100 * p).toFixed(0) + ' %';
  }

  function showSection(i) {
    var s = sections[i];
    if (!s) {
      return;
    }
    var bands = svg.querySelectorAll('.band');
    for (var k = 0; k < bands.length; k++) {
      bands[k].classList.toggle('selected', bands[k].getAttribute('data-section') === String(i));
    }
    var panel = document.getElementById('panel');
    panel.textContent = '';
    panel.setAttribute('data-section', String(i));
    var h = el('h2', 'title');
    var sw = el('span', 'swatch');
    sw.style.background = s.color;
    h.appendChild(sw);
    h.appendChild(document.createTextNode(s.department_name));
    panel.appendChild(h);
    panel.appendChild(el('p', 'where', 'Shelf ' + s.shelf + ', side ' + s.side));
    panel.appendChild(el('p', 'extent',
      s.start_m.toFixed(2) + ' m – ' + s.end_m.toFixed(2) + ' m · length ' + s.length_m.toFixed(2) + ' m'));
    panel.appendChild(el('h3', null, s.products.length + ' products'));
    var list = el('ul', null);
    list.id = 'products';
    s.products.forEach(function (p) {
      var li = el('li', 'product');
      var head = el('div', 'label');
      head.appendChild(el('span', 'name', p.name));
      head.appendChild(el('span', 'confidence', pct(p.confidence)));
      li.appendChild(head);
      li.appendChild(el('div', 'along', 'at ' + p.along_m.toFixed(2) + ' m'));
      if (p.alternatives.length) {
        li.appendChild(el('div', 'alternatives', 'also: ' + p.alternatives.map(function (a) {
          return a.name + ' ' + pct(a.prob);
        }).join(', ')));
      }
      if (p.crops.length) {
        var crops = el('div', 'crops');
        p.crops.forEach(function (src) {
          var img = el('img', 'crop');
          img.alt = p.name;
          img.src = src;
          crops.appendChild(img);
        });
        li.appendChild(crops);
      }
      list.appendChild(li);
    });
    panel.appendChild(list);
    panel.classList.remove('hidden');
  }

  svg.addEventListener('click', function (e) {
    if (dragged) {
      dragged = false;
      return;
    }
    var t = e.target;
    if (t && t.classList && t.classList.contains('band')) {
      showSection(Number(t.getAttribute('data-section')));
    }
  });
})();
